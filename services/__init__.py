"""uwb-follow services: the runtime every service shares, the `uwbf` CLI, and one package per service."""
