"""Operator and debugging commands: echo, hz, status, pub, control, schema, bench."""
