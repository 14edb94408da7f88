"""Fixtures for the explorer's rendering tests: one EGL context (Mesa llvmpipe) for the session."""
from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def gl_ctx():
    """A standalone moderngl EGL context; the GL tests skip (with the reason) if none can be made."""
    from modi.errors import RenderError

    try:
        from explorer.render.context import create_offscreen_context

        ctx = create_offscreen_context()
    except (RenderError, ImportError) as exc:
        pytest.skip(f"no OpenGL 3.3 context through EGL: {exc}")
    yield ctx
    ctx.release()


@pytest.fixture(scope="session")
def headless(gl_ctx):
    """A HeadlessRenderer (scene renderer + offscreen target) sharing the session context."""
    from explorer.render.headless import HeadlessRenderer

    r = HeadlessRenderer(gl_ctx)
    yield r
    r.release()
