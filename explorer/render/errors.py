"""The rendering layer's error: the OpenGL/EGL stack could not render (no context, bad size,
video encoder failure). A :class:`modi.ModiError`, so the CLIs print it as one line."""
from modi import ModiError


class RenderError(ModiError):
    """The OpenGL/EGL stack could not render (no context, bad size, encoder failure)."""
