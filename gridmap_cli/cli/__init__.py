"""The click layer: one module per command, thin over the library."""
