"""Graph bookkeeping of a stitch: connected components, the maximum spanning tree of the trusted
pairs, poses along a tree, and the cycle check that finds a tree edge most loops contradict."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanqc.registration.multiview.graph import GraphEdge, edge_residual
from scanqc.registration.transforms import Transform, invert

Key = tuple[int, int]  # a pair of scan indices, smaller first


class Components:
    """Union-find over scan indices."""

    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def find(self, a: int) -> int:
        while self.parent[a] != a:
            self.parent[a] = self.parent[self.parent[a]]
            a = self.parent[a]
        return a

    def union(self, a: int, b: int) -> bool:
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return False
        self.parent[max(ra, rb)] = min(ra, rb)
        return True

    def count(self) -> int:
        return len({self.find(i) for i in range(len(self.parent))})


def components(n: int, keys) -> Components:
    cc = Components(n)
    for k in keys:
        cc.union(*k)
    return cc


def tree_poses(root: int, tree: list[tuple[int, int, Transform]]) -> dict[int, Transform]:
    """World poses (root = identity) from spanning-tree edges (s, t, T_ts)."""
    adj: dict[int, list[tuple[int, Transform]]] = {}
    for s, t, T in tree:
        adj.setdefault(t, []).append((s, T))  # T_world_s = T_world_t @ T_ts
        adj.setdefault(s, []).append((t, invert(T)))
    poses = {root: np.eye(4)}
    stack = [root]
    while stack:
        a = stack.pop()
        for b, T_ab in adj.get(a, []):
            if b not in poses:
                poses[b] = poses[a] @ T_ab
                stack.append(b)
    return poses


def tree_path(tree: list[tuple[int, int, Transform]], a: int, b: int) -> list[int]:
    """Indices (into ``tree``) of the edges on the tree path between nodes a and b."""
    adj: dict[int, list[tuple[int, int]]] = {}
    for k, (s, t, _) in enumerate(tree):
        adj.setdefault(s, []).append((t, k))
        adj.setdefault(t, []).append((s, k))
    prev: dict[int, tuple[int, int] | None] = {a: None}
    stack = [a]
    while stack:
        u = stack.pop()
        for v, k in adj.get(u, []):
            if v not in prev:
                prev[v] = (u, k)
                stack.append(v)
    path, u = [], b
    while prev.get(u) is not None:
        u, k = prev[u]
        path.append(k)
    return path


def spanning_tree(n: int, keys, weight) -> tuple[list[Key], list[Key]]:
    """Maximum spanning forest (Kruskal, heaviest first, ties by key): (tree edges, the others)."""
    cc = Components(n)
    tree, non_tree = [], []
    for k in sorted(keys, key=lambda k: (-weight(k), k)):
        (tree if cc.union(*k) else non_tree).append(k)
    return tree, non_tree


@dataclass(frozen=True)
class CycleCheck:
    """Per tree edge, how many loop closures contradict it (``blame``) or agree (``support``);
    the loop closures that disagree with the tree, with the reason."""

    blame: dict
    support: dict
    loop_rejected: dict

    def worst(self) -> Key | None:
        """The tree edge more cycles contradict than support (the most so), or None."""
        worst = max(self.blame, key=lambda k: (self.blame[k] - self.support[k], k), default=None)
        return worst if worst is not None and self.blame[worst] > self.support[worst] else None


def cycle_check(
    n: int, tree: list[Key], non_tree: list[Key], local: dict, *, rot_gate: float, trans_gate: float
) -> CycleCheck:
    """Close every non-tree edge's loop through the tree and count, per tree edge on the loop,
    whether the loop disagrees (beyond the gates) or agrees."""
    tedges = [(s, t, local[(s, t)]) for s, t in tree]
    poses_all: dict[int, Transform] = {}
    for i in range(n):
        if i not in poses_all:
            poses_all.update(tree_poses(i, tedges))
    node_list = [poses_all[i] for i in range(n)]
    blame, support, loop_rejected = {k: 0 for k in tree}, {k: 0 for k in tree}, {}
    for k in non_tree:
        rot, tr = edge_residual(node_list, GraphEdge(k[0], k[1], local[k], np.eye(6), True))
        bad = rot > rot_gate or tr > trans_gate
        for m in tree_path(tedges, *k):
            (blame if bad else support)[tree[m]] += 1
        if bad:
            loop_rejected[k] = f"disagrees with the spanning tree by {rot:.2f} deg / {tr:.3g}"
    return CycleCheck(blame=blame, support=support, loop_rejected=loop_rejected)


@dataclass(frozen=True, eq=False)
class Placement:
    """The group of scans to place: the component holding the first scan (else the largest), its
    root (world frame) and the poses along the spanning tree. ``placed`` has one scan when no two
    could be registered together."""

    placed: tuple[int, ...]
    root: int
    poses: dict[int, Transform]


def placement(n: int, usable, tree, local: dict) -> Placement:
    cc = components(n, usable)
    comp_of = {i: cc.find(i) for i in range(n)}
    sizes = {c: sum(1 for i in range(n) if comp_of[i] == c) for c in set(comp_of.values())}
    main = comp_of[0] if sizes[comp_of[0]] > 1 else max(sizes, key=lambda c: (sizes[c], -c))
    placed = tuple(i for i in range(n) if comp_of[i] == main)
    root = placed[0]
    poses = tree_poses(root, [(s, t, local[(s, t)]) for s, t in tree if s in placed])
    return Placement(placed=placed, root=root, poses={i: poses[i] for i in placed})
