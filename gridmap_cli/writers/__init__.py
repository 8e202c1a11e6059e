"""Writers: one module per output format, and the atomic writing of a map's file set."""
