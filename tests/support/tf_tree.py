"""A TF tree from a bag's /tf and /tf_static, walked as tf2 would at a message's stamp.

tf2 answers ``lookupTransform(target, source, stamp)`` by walking from each frame up to the
common root; a static edge holds at every stamp, a dynamic one only between two of its samples
(it interpolates, it never extrapolates). :meth:`TfTree.path` does the same walk and says which
edge fails: an unknown frame, or a dynamic edge with no samples around the stamp.
"""

from __future__ import annotations

from bisect import bisect_left
from dataclasses import dataclass, field
import re


@dataclass
class Edge:
    parent: str
    static: bool
    stamps_ns: list[int] = field(default_factory=list)


class TfTree:
    def __init__(self):
        self.edges: dict[str, Edge] = {}   # child -> edge to its parent

    def add(self, parent: str, child: str, stamp_ns: int, *, static: bool) -> None:
        edge = self.edges.get(child)
        if edge is None:
            edge = self.edges[child] = Edge(parent, static)
        if edge.parent != parent:
            raise ValueError(f'{child} has two parents: {edge.parent} and {parent}')
        if edge.static != static:
            raise ValueError(f'{parent} -> {child} on both /tf and /tf_static')
        edge.stamps_ns.append(stamp_ns)

    def finish(self) -> None:
        for edge in self.edges.values():
            edge.stamps_ns.sort()

    def frames(self) -> set[str]:
        return set(self.edges) | {edge.parent for edge in self.edges.values()}

    def _chain(self, frame: str) -> list[str]:
        """``frame`` and its ancestors up to its tree's root."""
        chain = [frame]
        while chain[-1] in self.edges:
            chain.append(self.edges[chain[-1]].parent)
            if chain[-1] in chain[:-1]:
                raise ValueError(f'a cycle through {chain[-1]}')
        return chain

    def path(self, frame: str, target: str, stamp_ns: int, max_gap_ns: int) -> str | None:
        """None when ``frame`` has a transform to ``target`` at ``stamp_ns`` (through their
        common ancestor, each dynamic edge with a sample at most ``max_gap_ns`` before and after
        the stamp), else why not."""
        if frame not in self.frames() and frame != target:
            return f'no transform from {frame!r}: unknown frame'
        up, down = self._chain(frame), self._chain(target)
        if up[-1] != down[-1]:
            return f'{frame!r} (tree of {up[-1]!r}) and {target!r} (tree of {down[-1]!r}) ' \
                   'are not connected'
        common = next(f for f in up if f in down)
        edges = up[:up.index(common)] + down[:down.index(common)]
        for child in edges:
            edge = self.edges[child]
            if edge.static:
                continue
            stamps = edge.stamps_ns
            i = bisect_left(stamps, stamp_ns)
            after = stamps[i] if i < len(stamps) else None
            before = stamps[i - 1] if i > 0 else None
            if after == stamp_ns:
                before = after
            if before is None or after is None or stamp_ns - before > max_gap_ns \
                    or after - stamp_ns > max_gap_ns:
                return (f'{edge.parent} -> {child}: no samples around the stamp '
                        f'(before {before}, after {after}, stamp {stamp_ns})')
        return None

    def span_ns(self) -> tuple[int, int]:
        """The stretch every dynamic edge covers: (latest first sample, earliest last)."""
        dynamic = [e.stamps_ns for e in self.edges.values() if not e.static]
        return max(s[0] for s in dynamic), min(s[-1] for s in dynamic)


_PATTERNS = [(re.compile(r'ujoint\d+'), 'ujoint<i>'), (re.compile(r'link\d+'), 'link<k>'),
             (re.compile(r'_ir\d+'), '_ir<j>'), (re.compile(r'_cell\d+'), '_cell<j>')]


def frame_pattern(frame: str) -> str:
    """A frame name with its indices as docs/interfaces.md writes them (``link<k>_ir<j>``)."""
    for pattern, replacement in _PATTERNS:
        frame = pattern.sub(replacement, frame)
    return frame
