"""The HTTP API, one router per resource (OpenAPI at /docs)."""
