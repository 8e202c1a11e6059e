"""The pure core of gridmap: records, geometry, ray casting, sensor model and the grid.

Nothing in this package opens a file, prints, or imports click: it takes numbers and
numpy arrays and gives numbers and numpy arrays back. The readers, writers and the
command-line layer build on it; it builds on numpy and the compiled kernel only.
"""
