"""The operator console's server: the web API, its database, the rig link, the 3D view."""
