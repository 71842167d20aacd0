"""Pure geometry: numpy/scipy only, no file I/O, no torch."""
