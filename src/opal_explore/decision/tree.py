"""Selection tree memory and DFS-style recovery (paper Sec. III-E).

Each branch point (|V| > 1) becomes a node recording its candidate frontiers (their ids and their
cells), the chosen continuation and its parent. A |V| = 1 move continues the current node. Frontier
ids change when a cluster changes, so a remembered candidate counts as *unresolved* while some
current, admissible cluster still overlaps its cells. When |V| = 0 the robot relays back to the
nearest ancestor (walking up from the current node) that has unresolved candidates and decides
again there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np


@dataclass
class TreeNode:
    id: int
    parent: int | None
    position: np.ndarray  # (3,) where the branch decision was taken
    candidates: dict[int, np.ndarray]  # frontier id at the time -> its cells (flat indices)
    chosen: list[int] = field(default_factory=list)  # chosen candidate ids, in order
    exhausted: bool = False  # set when a decision taken again here found nothing to do

    def record(self) -> dict:
        return {
            "id": self.id,
            "parent": self.parent,
            "position": [round(float(v), 3) for v in self.position],
            "candidates": sorted(int(k) for k in self.candidates),
            "chosen": [int(c) for c in self.chosen],
            "exhausted": self.exhausted,
        }


class SelectionTree:
    """Branch history: nodes, the current node, and the recovery search over ancestors."""

    def __init__(self) -> None:
        self.nodes: list[TreeNode] = []
        self.current: int | None = None

    def add_branch(self, position, candidates: dict[int, np.ndarray], chosen_id: int) -> TreeNode:
        """A new branch point below the current node; it becomes the current node."""
        node = TreeNode(
            id=len(self.nodes), parent=self.current, position=np.asarray(position, dtype=float).copy(),
            candidates={int(k): np.asarray(v, dtype=np.int64) for k, v in candidates.items()},
            chosen=[int(chosen_id)],
        )
        self.nodes.append(node)
        self.current = node.id
        return node

    def choose_again(self, node_id: int, candidates: dict[int, np.ndarray], chosen_id: int) -> TreeNode:
        """A decision taken again at a node the robot relayed back to: merge candidates, record choice."""
        node = self.nodes[node_id]
        for k, v in candidates.items():
            node.candidates[int(k)] = np.asarray(v, dtype=np.int64)
        node.chosen.append(int(chosen_id))
        self.current = node_id
        return node

    def ancestors(self, node_id: int | None) -> list[int]:
        """``node_id`` and its ancestors, nearest first."""
        out: list[int] = []
        while node_id is not None:
            out.append(node_id)
            node_id = self.nodes[node_id].parent
        return out

    def unresolved(self, node_id: int, is_open: Callable[[np.ndarray], bool]) -> list[int]:
        """Candidate ids of a node whose cells a current admissible cluster still overlaps."""
        node = self.nodes[node_id]
        return [cid for cid, cells in node.candidates.items() if is_open(cells)]

    def recovery_node(self, is_open: Callable[[np.ndarray], bool],
                      reachable: Callable[[np.ndarray], bool] = lambda p: True) -> int | None:
        """Nearest ancestor of the current node (itself first) with unresolved candidates.

        Exhausted nodes and nodes the robot cannot reach are skipped. None: the tree is exhausted.
        """
        for nid in self.ancestors(self.current):
            node = self.nodes[nid]
            if node.exhausted:
                continue
            if self.unresolved(nid, is_open) and reachable(node.position):
                return nid
        return None
