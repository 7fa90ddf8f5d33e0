"""The operator client: the browser page and its server (issue "ground service and operator client")."""
