"""GLSL sources (package data ``explorer.shaders``; read through :mod:`explorer.render.programs`)."""
