"""Per-level connectivity the networks consume, from the skeleton hierarchy or a plain grid."""
from __future__ import annotations

from dataclasses import dataclass

from modi.motion.hierarchy import Level


@dataclass
class LevelTopology:
    """n_entities; inplace[e] = input entities of e; down[c] = finer entities pooled into c (None at
    the finest level); parent_of[f] = coarser entity feeding f (None at the coarsest level)."""

    n_entities: int
    inplace: list[list[int]]
    down: list[list[int]] | None
    parent_of: list[int] | None


def skeleton_topology(levels: list[Level]) -> list[LevelTopology]:
    out = []
    for i, lv in enumerate(levels):
        parent_of = None
        if i > 0:
            coarse = levels[i - 1]
            parent_of = [0] * lv.n_entities
            for c, group in enumerate(coarse.groups):
                for f in group:
                    parent_of[f] = c
        out.append(LevelTopology(lv.n_entities, [list(n) for n in lv.neighbours],
                                 [list(g) for g in lv.groups] if lv.groups else None, parent_of))
    return out


def grid_topology(levels: list[Level]) -> list[LevelTopology]:
    """Skeleton-unaware ablation: entities are rows of an image; 3-tall kernels over neighbouring
    rows (index order), pooling by index ranges. Same entity counts as the skeleton levels."""
    sizes = [lv.n_entities for lv in levels]
    out = []
    for i, n in enumerate(sizes):
        inplace = [[x if 0 <= x < n else -1 for x in (e - 1, e, e + 1)] for e in range(n)]
        parent_of = [f * sizes[i - 1] // n for f in range(n)] if i > 0 else None
        down = None
        if i < len(sizes) - 1:
            nf = sizes[i + 1]
            down = [[f for f in range(nf) if f * n // nf == c] for c in range(n)]
        out.append(LevelTopology(n, inplace, down, parent_of))
    return out
