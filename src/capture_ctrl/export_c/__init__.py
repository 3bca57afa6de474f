"""C sources of the exported controller (copied by capture_ctrl.export)."""
