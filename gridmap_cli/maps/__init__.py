"""Map files: the YAML descriptor, images, raster conversion, npy, loading and rendering."""
