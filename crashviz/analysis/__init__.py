"""Studies, reconstruction, validation against crash tests, reports, the kernels' compile."""
