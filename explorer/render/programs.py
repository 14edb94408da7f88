"""GLSL loading (``#include "file"`` and injected ``#define``s) and small GPU buffer helpers."""

from __future__ import annotations

import re
from importlib.resources import files
from pathlib import Path

import numpy as np

from .errors import RenderError

SHADER_DIR = Path(str(files("explorer.shaders")))  # shaders/ of the checkout, installed as package data
_INCLUDE = re.compile(r'^\s*#include\s+"([^"]+)"\s*$', re.M)


def read_shader(shader_dir: Path, name: str, defines=()) -> str:
    path = Path(shader_dir) / name
    try:
        src = path.read_text()
    except OSError as exc:
        raise RenderError(f"{path}: cannot read shader ({exc})") from exc
    src = _INCLUDE.sub(lambda m: (Path(shader_dir) / m.group(1)).read_text(), src)
    if defines:
        head, _, rest = src.partition("\n")  # '#version ...' must stay first
        src = head + "\n" + "".join(f"#define {d}\n" for d in defines) + rest
    return src


def load_program(ctx, shader_dir, vert: str, frag: str, defines=()):
    shader_dir = Path(shader_dir) if shader_dir is not None else SHADER_DIR
    try:
        return ctx.program(
            vertex_shader=read_shader(shader_dir, vert, defines),
            fragment_shader=read_shader(shader_dir, frag, defines),
        )
    except RenderError:
        raise
    except Exception as exc:
        raise RenderError(f"{shader_dir / vert} + {frag}: shader build failed: {exc}") from exc


_UNIFORMS: dict[int, dict] = {}


def _uniforms_of(prog) -> dict:
    key = id(prog)
    table = _UNIFORMS.get(key)
    if table is None or table.get("__prog__") is not prog:
        table = {name: prog[name] for name in prog if hasattr(prog[name], "write")}
        table["__prog__"] = prog
        _UNIFORMS[key] = table
    return table


def set_uniforms(prog, **values) -> None:
    """Set the uniforms a program actually uses (others are skipped).

    numpy arrays are written as float32 bytes; (4, 4) arrays are transposed to column-major."""
    table = _uniforms_of(prog)
    for name, value in values.items():
        u = table.get(name)
        if u is None or name == "__prog__":
            continue
        if isinstance(value, np.ndarray):
            v = value.T if value.shape == (4, 4) else value
            u.write(np.ascontiguousarray(v, np.float32).tobytes())
        else:
            u.value = value


class DynamicBuffer:
    """A GPU buffer written with ``buffer.write`` each frame, reallocated (x1.5) only when it must grow.

    ``generation`` changes on every reallocation so dependents can rebuild their vertex arrays."""

    def __init__(self, ctx, reserve_bytes: int = 4096):
        self.ctx = ctx
        self.buffer = ctx.buffer(reserve=max(int(reserve_bytes), 64), dynamic=True)
        self.generation = 0
        self.nbytes = 0

    def write(self, data: np.ndarray) -> None:
        data = np.ascontiguousarray(data, np.float32)
        n = data.nbytes
        if n > self.buffer.size:
            self.buffer.release()
            self.buffer = self.ctx.buffer(reserve=int(n * 1.5) + 64, dynamic=True)
            self.generation += 1
        if n:
            # orphan first: the driver hands out fresh storage instead of waiting for queued draws
            # that still read last frame's data (llvmpipe would otherwise stall the pipeline)
            self.buffer.orphan()
            self.buffer.write(data.tobytes())
        self.nbytes = n

    def release(self) -> None:
        self.buffer.release()


class MeshBuffers:
    """Static vertex + index buffers of one indexed mesh (vertex attributes interleaved)."""

    def __init__(self, ctx, vertex_data: np.ndarray, indices: np.ndarray):
        self.vbo = ctx.buffer(np.ascontiguousarray(vertex_data).tobytes())
        self.ibo = ctx.buffer(np.ascontiguousarray(indices, np.uint32).tobytes())
        self.n_indices = int(np.asarray(indices).size)

    def release(self) -> None:
        self.vbo.release()
        self.ibo.release()


class TextureRing:
    """Per-character rows of RGBA32F texels (e.g. 4 texels per matrix), rewritten every frame.

    A ring of textures is used in turn: overwriting a texture the GPU still reads for the previous
    frame would make the driver wait (llvmpipe has no texture orphaning)."""

    def __init__(self, ctx, slots: int = 3):
        self.ctx = ctx
        self.slots = slots
        self.textures: list = [None] * slots
        self.slot = 0
        self.shape = (0, 0)  # (texels per row, rows) allocated

    @property
    def texture(self):
        return self.textures[self.slot]

    def write(self, texels: np.ndarray):
        """texels (rows, width, 4) float32 -> the texture now holding them (rows = characters)."""
        import moderngl

        rows, width = texels.shape[:2]
        if width != self.shape[0] or rows > self.shape[1]:
            self.release()
            self.shape = (width, max(rows, int(self.shape[1] * 1.5) if width == self.shape[0] else rows, 1))
        self.slot = (self.slot + 1) % self.slots
        if self.textures[self.slot] is None:
            tex = self.ctx.texture(self.shape, 4, dtype="f4")
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self.textures[self.slot] = tex
        self.texture.write(np.ascontiguousarray(texels, np.float32).tobytes(), viewport=(0, 0, width, rows))
        return self.texture

    def release(self) -> None:
        for tex in self.textures:
            if tex is not None:
                tex.release()
        self.textures = [None] * self.slots
        self.shape = (0, 0)
