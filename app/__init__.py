"""ScanQC front ends: CLI (typer). They adapt the `registration` library and compute nothing of their own."""
