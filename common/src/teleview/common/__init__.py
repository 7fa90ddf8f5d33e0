"""Shared by every teleview component: messages, config, geometry, camera models, the CLI."""
