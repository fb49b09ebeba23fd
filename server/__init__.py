"""The operator console's server side; for now its command line (:mod:`server.cli`)."""
