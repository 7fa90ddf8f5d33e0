"""Deploying teleview: the router's access control and its config, the router itself, certificates
for a fleet, and the network namespaces the deployment tests run hosts in."""
