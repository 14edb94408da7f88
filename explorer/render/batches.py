"""Instanced character batches: one draw call per pass for the whole crowd (instance = character).

* ``StickBatch``: a prism per bone + a sphere per joint; part matrices and colours in a texture.
* ``SkinnedBatch``: the mannequin mesh drawn instanced (gl_InstanceID = character), skinned in the
  vertex shader from bone matrices stored in an RGBA32F texture (4 texels = the 4 rows per matrix).
"""

from __future__ import annotations

import moderngl
import numpy as np

from .mannequin import MannequinMesh, icosphere, octahedron, prism
from .programs import DynamicBuffer, MeshBuffers, TextureRing, set_uniforms
from .skeleton_pose import BoneLayout, bone_frames, rigid_inverse, skinning_matrices, stick_matrices

BONES_TEXTURE_UNIT = 1


def program_layout(prog, buffer, fmt: str, *attrs) -> tuple | None:
    """``(buffer, fmt, *attrs)`` for ``ctx.vertex_array`` with the attributes ``prog`` lacks (the
    compiler dropped them, e.g. normals in a depth pass) turned into padding; None when it uses none.

    moderngl's ``skip_errors`` is no substitute: it maps a missing name to location -1, which is
    ``gl_InstanceID``'s, and so calls glVertexAttribPointer(-1) -> GL_INVALID_VALUE."""
    tokens = fmt.split()
    divisor = ""
    if "/" in tokens[-1]:
        tokens[-1], divisor = tokens[-1].split("/")
        divisor = "/" + divisor
    if len(tokens) != len(attrs):
        raise ValueError(f"format {fmt!r} does not match attributes {attrs}")
    kept, out = [], []
    for token, name in zip(tokens, attrs):
        if isinstance(prog.get(name, None), moderngl.Attribute):
            kept.append(name)
            out.append(token)
        else:  # e.g. '3f' -> '3x4': the same 12 bytes, skipped
            count, kind = int(token[:-1] or 1), token[-1]
            if kind not in "fiu":
                raise ValueError(f"cannot pad attribute format {token!r}")
            out.append(f"{count}x4")
    return (buffer, " ".join(out) + divisor, *kept) if kept else None


class _InstancedShape:
    """One static indexed mesh drawn with a (possibly shared) instance buffer; a VAO per program."""

    def __init__(self, ctx, mesh: MeshBuffers, mesh_format: str, mesh_attrs, inst_format: str, inst_attrs,
                 instances: DynamicBuffer | None = None):
        self.ctx = ctx
        self.mesh = mesh
        self.mesh_layout = (mesh_format, *mesh_attrs)
        self.inst_layout = (inst_format, *inst_attrs)
        self.owns_instances = instances is None
        self.instances = instances or DynamicBuffer(ctx)
        self._vaos: dict[int, tuple[int, object]] = {}

    def render(self, prog, count: int) -> None:
        if count == 0:
            return
        gen, vao = self._vaos.get(prog.glo, (-1, None))
        if gen != self.instances.generation:
            if vao is not None:
                vao.release()
            content = [c for c in (program_layout(prog, self.mesh.vbo, *self.mesh_layout),
                                   program_layout(prog, self.instances.buffer, *self.inst_layout)) if c]
            vao = self.ctx.vertex_array(prog, content, index_buffer=self.mesh.ibo, index_element_size=4)
            self._vaos[prog.glo] = (self.instances.generation, vao)
        vao.render(moderngl.TRIANGLES, instances=count)

    def release(self) -> None:
        for _, vao in self._vaos.values():
            vao.release()
        self._vaos.clear()
        if self.owns_instances:
            self.instances.release()
        self.mesh.release()


# (prism segments, joint sphere, big joint sphere such as the head): icosphere level, -1 = octahedron,
# None = left out.  0: close-ups, 1: distant crowds, 2: the shadow pass (small joints cast no shadow)
STICK_LODS = ((6, 1, 1), (4, -1, 0), (4, None, 0))


def _sphere(level):
    if level is None:
        return None
    p, i = icosphere(level) if level >= 0 else octahedron()
    return p, p, i


def _stick_mesh(n_bones: int, big: tuple, segments: int, level: int, big_level: int):
    """Unit prisms (parts 0..B-1) then unit spheres (parts B.., one per drawn joint; ``big`` flags the
    large ones) in one indexed mesh."""
    pp, pn, pi = prism(segments)
    small, large = _sphere(level), _sphere(big_level)
    parts = [(pp, pn, pi)] * n_bones + [large if b else small for b in big]
    parts = [(k, part) for k, part in enumerate(parts) if part is not None]
    v = np.zeros(sum(len(p) for _, (p, _, _) in parts), [("p", "f4", 3), ("n", "f4", 3), ("k", "i4")])
    idx, base = [], 0
    for k, (p, n, i) in parts:
        v["p"][base:base + len(p)], v["n"][base:base + len(p)], v["k"][base:base + len(p)] = p, n, k
        idx.append(i.reshape(-1) + base)
        base += len(p)
    return v, np.concatenate(idx).astype(np.uint32)


class StickBatch:
    """Stick figures for N characters: a prism per bone and a sphere per joint, drawn with one
    instanced call per pass (instance = character). Every part's matrix and colour live in a
    texture row per character (4 texels per part), fetched with texelFetch by gl_InstanceID.

    Levels of detail (``STICK_LODS``): hexagonal prisms + icospheres for close-ups; square prisms +
    octahedra for distant crowds; square prisms + the head only for the shadow pass."""

    def __init__(self, ctx, programs: dict):
        self.ctx = ctx
        self.programs = programs  # 'stick', 'stick_far' (1-tap shadow lookup), 'stick_shadow'
        self.parts = TextureRing(ctx)
        self.instances = DynamicBuffer(ctx)
        self._shapes: dict[tuple, _InstancedShape] = {}
        self._key = (0, ())
        self.count = 0

    def _shape(self, lod: int) -> _InstancedShape:
        key = (*self._key, lod)
        if key not in self._shapes:
            v, i = _stick_mesh(*self._key, *STICK_LODS[lod])
            self._shapes[key] = _InstancedShape(self.ctx, MeshBuffers(self.ctx, v, i), "3f 3f 1i",
                                                ("in_position", "in_normal", "in_part"), "1f/i", ("in_flags",),
                                                self.instances)  # fmt: skip
        return self._shapes[key]

    def update(self, layout: BoneLayout, joints: np.ndarray, colors: np.ndarray, flags: np.ndarray,
               bone_radius, joint_radius: np.ndarray, joint_mask: np.ndarray | None = None,
               joint_colors: np.ndarray | None = None, with_joints: bool = True) -> None:
        """joints (N, J, 3); colors (N, 4); flags (N,); bone_radius scalar or (B,); joint_radius (J,);
        joint_colors (N, J, 4) overrides the joint spheres' colours."""
        n, nj = joints.shape[:2]
        sel = np.zeros(0, np.int64) if not with_joints else (np.arange(nj) if joint_mask is None else np.nonzero(joint_mask)[0])
        nb, ns = layout.n_bones, len(sel)
        parts = np.zeros((n, nb + ns, 4, 4), np.float32)
        parts[:, :nb] = stick_matrices(layout, joints, bone_radius)
        parts[:, :nb, 3] = colors[:, None, :]
        rad = np.asarray(joint_radius, np.float32)[sel]
        for a in range(3):
            parts[:, nb:, a, a] = rad[None]
            parts[:, nb:, a, 3] = joints[:, sel, a]
        parts[:, nb:, 3] = colors[:, None, :] if joint_colors is None else joint_colors[:, sel]
        self.parts.write(parts.reshape(n, 4 * (nb + ns), 4))
        self.instances.write(np.asarray(flags, np.float32).reshape(n, 1))
        big = tuple(bool(b) for b in rad > 1.8 * np.median(rad)) if ns else ()
        self._key, self.count = (nb, big), n

    def draw(self, shadow: bool = False, far: bool = False) -> None:
        """``far``: low-poly spheres and the 1-tap shadow lookup (distant crowds)."""
        if self.count == 0:
            return
        prog = self.programs["stick_shadow" if shadow else ("stick_far" if far else "stick")]
        self.parts.texture.use(location=BONES_TEXTURE_UNIT)
        set_uniforms(prog, u_parts=BONES_TEXTURE_UNIT)
        self._shape(2 if shadow else (1 if far else 0)).render(prog, self.count)

    def release(self) -> None:
        for shape in self._shapes.values():
            shape.release()
        self._shapes.clear()
        self.instances.release()
        self.parts.release()


class SkinnedBatch:
    """The mannequin of one skeleton (one mesh per level of detail), instanced per character,
    skinned on the GPU. All LODs share the bone texture and the per-character instance buffer."""

    def __init__(self, ctx, programs: dict):
        self.ctx = ctx
        self.programs = programs  # 'skinned', 'skinned_far', 'skinned_shadow'
        self.meshes: list[MannequinMesh] = []
        self.shapes: list[_InstancedShape] = []
        self.instances = DynamicBuffer(ctx)
        self.rest_inverse: np.ndarray | None = None
        self.bones = TextureRing(ctx)
        self.count = 0

    def set_meshes(self, meshes: list[MannequinMesh], rest: np.ndarray) -> None:
        """``meshes``: LOD 0 (detailed), LOD 1, ... of the same skeleton and rest pose."""
        for shape in self.shapes:
            shape.release()
        self.shapes, self.meshes = [], list(meshes)
        for mesh in meshes:
            v = np.zeros(mesh.n_vertices, [("p", "f4", 3), ("n", "f4", 3), ("b", "i4", 2), ("w", "f4", 2)])
            v["p"], v["n"], v["b"], v["w"] = mesh.positions, mesh.normals, mesh.bone_ids, mesh.weights
            self.shapes.append(_InstancedShape(
                self.ctx, MeshBuffers(self.ctx, v, mesh.indices), "3f 3f 2i 2f",
                ("in_position", "in_normal", "in_bones", "in_weights"),
                "4f 4f 4f 1f/i", ("in_color", "in_foot_l", "in_foot_r", "in_flags"), self.instances,
            ))  # fmt: skip
        self.rest_inverse = rigid_inverse(bone_frames(meshes[0].layout, np.asarray(rest, np.float32)[None]))[0]

    def update(self, joints: np.ndarray, colors: np.ndarray, flags: np.ndarray, feet: np.ndarray) -> None:
        """joints (N, J, 3); colors (N, 4); flags (N,); feet (N, 2, 4) = foot xyz + contact weight."""
        n = len(joints)
        layout = self.meshes[0].layout
        nb = layout.n_bones
        mats = skinning_matrices(layout, joints, self.rest_inverse)  # (N, B, 4, 4)
        self.bones.write(mats.reshape(n, 4 * nb, 4))  # texel k of a bone = row k
        inst = np.empty((n, 13), np.float32)
        inst[:, :4] = colors
        inst[:, 4:12] = feet.reshape(n, 8)
        inst[:, 12] = flags
        self.instances.write(inst)
        self.count = n

    def draw(self, shadow: bool = False, lod: int = 0) -> None:
        if not self.shapes or self.bones.texture is None:
            return
        lod = min(lod, len(self.shapes) - 1)
        prog = self.programs["skinned_shadow" if shadow else ("skinned_far" if lod > 0 else "skinned")]
        self.bones.texture.use(location=BONES_TEXTURE_UNIT)
        set_uniforms(prog, u_bones=BONES_TEXTURE_UNIT)
        self.shapes[lod].render(prog, self.count)

    def release(self) -> None:
        for shape in self.shapes:
            shape.release()
        self.instances.release()
        self.bones.release()
