"""Training data: windowed dataset files from BVH sources, and a synthetic walk."""
