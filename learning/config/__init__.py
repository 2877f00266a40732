"""Configuration: config files and the checks of every field."""
