"""MoDi's skeleton pooling hierarchy, computed from a parents list.

Entities at every level are ``n_rot`` rotation entities (a tree; entity 0 is the root), then one
root-displacement entity, then one foot-contact entity per foot (always two, so every contact
entity has a source when upsampling). Pooling (coarse <- fine) alternates between

* chain pooling: inside each maximal chain of single-child entities, pair consecutive entities
  (an odd chain's last group takes three);
* leaf pooling, when no chain is left: all children of each entity merge into one entity.

The root entity always maps to itself. Levels are ordered coarse -> fine.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Level:
    """One level. ``groups[i]`` lists the entities of the next finer level pooled into entity i
    (only for non-finest levels); ``neighbours[i]`` is the distance-1 neighbourhood (self first)."""

    parents: list[int]                # (n_rot,) over rotation entities
    feet: tuple[int, int]             # rotation entity holding the left / right foot
    members: list[list[int]]          # finest-level joints inside each rotation entity
    groups: list[list[int]] | None    # (n_entities,) -> fine entity indices, None at the finest
    neighbours: list[list[int]]       # (n_entities,) distance-1 lists

    @property
    def n_rot(self) -> int:
        return len(self.parents)

    @property
    def n_entities(self) -> int:
        return self.n_rot + 3

    @property
    def pos_entity(self) -> int:
        return self.n_rot

    @property
    def contact_entities(self) -> tuple[int, int]:
        return self.n_rot + 1, self.n_rot + 2


def _children(parents: list[int]) -> list[list[int]]:
    kids: list[list[int]] = [[] for _ in parents]
    for j, p in enumerate(parents):
        if p >= 0:
            kids[p].append(j)
    return kids


def _chain_groups(parents: list[int]) -> list[list[int]] | None:
    """Pair entities along single-child chains; None when there is no chain longer than one."""
    kids = _children(parents)
    chains: list[list[int]] = []
    for start in range(1, len(parents)):
        p = parents[start]
        if p != 0 and len(kids[p]) == 1:
            continue  # not the top of a chain
        chain = [start]
        while len(kids[chain[-1]]) == 1:
            chain.append(kids[chain[-1]][0])
        chains.append(chain)
    if all(len(c) < 2 for c in chains):
        return None
    groups = [[0]]
    for chain in chains:
        n = len(chain)
        cuts = list(range(0, n - 1, 2)) if n > 1 else [0]  # an odd chain's last group takes three
        for a, b in zip(cuts, cuts[1:] + [n]):
            groups.append(chain[a:b])
    return groups


def _leaf_groups(parents: list[int]) -> list[list[int]]:
    kids = _children(parents)
    groups = [[0]]
    for j in range(len(parents)):
        if kids[j]:
            groups.append(list(kids[j]))
    return groups


def pool_once(parents: list[int]) -> tuple[list[int], list[list[int]]]:
    """One pooling step: returns (coarse parents, groups of fine entities per coarse entity)."""
    groups = _chain_groups(parents) or _leaf_groups(parents)
    # Order coarse entities so that parents precede children (sort by smallest member).
    order = sorted(range(len(groups)), key=lambda g: min(groups[g]))
    groups = [groups[g] for g in order]
    owner = {f: g for g, members in enumerate(groups) for f in members}
    coarse_parents = [-1] + [owner[parents[min(members)]] for members in groups[1:]]
    return coarse_parents, groups


def _neighbours(parents: list[int], feet: tuple[int, int]) -> list[list[int]]:
    n = len(parents)
    kids = _children(parents)
    pos, contacts = n, (n + 1, n + 2)
    nb: list[list[int]] = []
    for e in range(n):
        lst = [e] + ([parents[e]] if parents[e] >= 0 else []) + kids[e]
        if e == 0 or parents[e] == 0:
            lst.append(pos)
        lst += [c for c, f in zip(contacts, feet) if f == e]
        nb.append(lst)
    nb.append([pos, 0] + kids[0])
    for c, f in zip(contacts, feet):
        nb.append([c, f])
    return nb


def build_hierarchy(parents, feet: tuple[int, int], n_levels: int = 5) -> list[Level]:
    """Levels coarse -> fine for a joint tree; pads with identity levels if it pools too fast."""
    fine = [int(p) for p in parents]
    chain = [(fine, None)]  # (parents at level, groups mapping this level -> the finer one)
    while len(chain[-1][0]) > 2:
        coarse, groups = pool_once(chain[-1][0])
        if len(coarse) == len(chain[-1][0]):
            break
        chain.append((coarse, groups))
    # chain[k] = (parents at k-th coarsening, groups from that level into level k-1)
    levels_parents = [c[0] for c in chain][::-1]            # coarse -> fine
    groups_to_finer = [c[1] for c in chain][::-1][:-1]      # for each non-finest level
    while len(levels_parents) < n_levels:
        levels_parents.insert(0, levels_parents[0])
        groups_to_finer.insert(0, [[i] for i in range(len(levels_parents[0]))])
    if len(levels_parents) > n_levels:
        drop = len(levels_parents) - n_levels
        levels_parents, groups_to_finer = levels_parents[drop:], groups_to_finer[drop:]

    # Finest-joint membership and foot entity per level, from fine to coarse.
    members = [[[j] for j in range(len(fine))]]
    for groups in reversed(groups_to_finer):
        finer = members[0]
        members.insert(0, [sorted(j for f in g for j in finer[f]) for g in groups])
    levels: list[Level] = []
    for li, par in enumerate(levels_parents):
        mem = members[li]
        lf = tuple(next(i for i, m in enumerate(mem) if foot in m) for foot in feet)
        if li < len(levels_parents) - 1:
            n_fine = len(levels_parents[li + 1])
            g = [list(x) for x in groups_to_finer[li]] + [[n_fine], [n_fine + 1], [n_fine + 2]]
        else:
            g = None
        levels.append(Level(par, lf, mem, g, _neighbours(par, lf)))
    return levels


def describe(levels: list[Level], names: list[str]) -> list[str]:
    """Human-readable lines: entities per level with the joints each one holds."""
    out = []
    for i, lv in enumerate(levels):
        ents = ["+".join(names[j] for j in m) for m in lv.members]
        out.append(f"level {i}: {lv.n_entities} entities = {lv.n_rot} rotation + root + 2 contacts: "
                   + ", ".join(f"[{e}]" for e in ents))
    return out


def pooling_matrix(level: Level, n_fine: int) -> np.ndarray:
    """(n_fine, n_coarse) 0/1 matrix: fine entity f belongs to coarse entity c."""
    m = np.zeros((n_fine, level.n_entities), dtype=np.float32)
    for c, g in enumerate(level.groups or []):
        m[g, c] = 1.0
    return m
