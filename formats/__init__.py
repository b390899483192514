"""File formats: one module per format, read_*/write_* pairs over bytes-level decode/encode."""
