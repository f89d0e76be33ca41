"""sysid layer."""
