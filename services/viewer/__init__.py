"""The Rerun live view (`uwbf viewer`): entity paths, per-message logging, blueprint, service."""
