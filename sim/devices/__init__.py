"""Device-level twins: Qorvo UART pty, MAVLink vehicle, fake QTM RT server."""
