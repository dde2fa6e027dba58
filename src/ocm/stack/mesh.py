"""The whole OCM as one bar-and-hinge truss: N Yoshimura layers sharing their corner rings.

Node numbering (natural layer order, which keeps the stiffness banded by layer;
k = 0..n-1 around the circumference, j = 0..N counting corner rings from the base):

* corner ring j, node k:       ``3 n j + k``       (j = 0..N; ring 0 and ring N are the end rings)
* middle ring of layer j:      ``3 n j + n + k``   (j = 0..N-1; the per-layer ``a2_k``)
* mid node of layer j:         ``3 n j + 2 n + k`` (the per-layer ``m_k``)

so there are ``n (3N + 1)`` nodes. Layer j uses the per-layer templates of
:mod:`ocm.layer` with ``a1`` = ring j and ``a3`` = ring j + 1; the bars of a shared
ring appear once. Hinges are every bar between two lateral facets, except the edges
of the two end rings (bonded to the end plates) and, when ``ring_creases`` is off,
the edges of the shared rings (the per-layer model's count, which leaves them out).
The chamber is closed by two end caps (fans from ring node 0); with the volume origin
at the base centre the enclosed volume is the sum of signed tetrahedra (eq. 7).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ocm.design import Design
from ocm.layer import END_RING_BARS, LayerGeometry, hinges_from_facets


@dataclass(frozen=True)
class StackMesh:
    """Connectivity and rest shape of an N-layer stack of one design."""

    design: Design
    ring_creases: bool = True

    @property
    def n(self) -> int:
        return self.design.n

    @property
    def N(self) -> int:
        return self.design.N

    @cached_property
    def layer(self) -> LayerGeometry:
        return LayerGeometry(self.design)

    @property
    def n_nodes(self) -> int:
        """n (3N + 1)."""
        return self.n * (3 * self.N + 1)

    def ring_nodes(self, j: int) -> np.ndarray:
        """Node indices of corner ring j (0 = base, N = top), k = 0..n-1."""
        return 3 * self.n * j + np.arange(self.n)

    def layer_map(self, j: int) -> np.ndarray:
        """Global index of every per-layer node (0..4n-1) of layer j."""
        n, k = self.n, np.arange(self.n)
        base = 3 * n * j
        return np.concatenate([base + k, base + n + k, base + 3 * n + k, base + 2 * n + k])

    @cached_property
    def bars(self) -> np.ndarray:
        """(10nN - n(N-1), 2) bars, layer by layer in the per-layer template order; a shared
        ring's edges once (as the lower layer's top edges)."""
        lb = self.layer.bars
        bottom = np.tile(np.arange(10), self.n) == END_RING_BARS[0]
        return np.vstack([self.layer_map(j)[lb if j == 0 else lb[~bottom]] for j in range(self.N)])

    @cached_property
    def facets(self) -> np.ndarray:
        """(6nN, 3) outward-oriented lateral triangles, layer by layer."""
        lf = self.layer.facets
        return np.vstack([self.layer_map(j)[lf] for j in range(self.N)])

    @cached_property
    def caps(self) -> np.ndarray:
        """(2(n-2), 3) outward-oriented end-cap triangles (fans from ring node 0)."""
        k = np.arange(1, self.n - 1)
        b, t = self.ring_nodes(0), self.ring_nodes(self.N)
        bottom = np.column_stack([np.full(len(k), b[0]), b[k + 1], b[k]])
        top = np.column_stack([np.full(len(k), t[0]), t[k], t[k + 1]])
        return np.vstack([bottom, top])

    @cached_property
    def surface(self) -> np.ndarray:
        """The closed, outward-oriented chamber surface: lateral facets then caps."""
        return np.vstack([self.facets, self.caps])

    def ring_edges(self, j: int) -> np.ndarray:
        """(n, 2) edges of corner ring j."""
        r = self.ring_nodes(j)
        return np.column_stack([r, np.roll(r, -1)])

    @cached_property
    def hinges_and_kind(self):
        """Hinges (i, j, k, l) and a flag per hinge: True for a shared-ring crease."""
        skip = [self.ring_edges(0), self.ring_edges(self.N)]
        if not self.ring_creases:
            skip += [self.ring_edges(j) for j in range(1, self.N)]
        hinges = hinges_from_facets(self.bars, self.facets, skip=np.vstack(skip))
        crease = hinges[:, 1:3]
        ring_of = np.where(crease % (3 * self.n) < self.n, crease // (3 * self.n), -1)
        is_ring = (ring_of[:, 0] >= 0) & (ring_of[:, 0] == ring_of[:, 1])
        return hinges, is_ring

    @property
    def hinges(self) -> np.ndarray:
        return self.hinges_and_kind[0]

    @property
    def ring_crease(self) -> np.ndarray:
        """True for the hinges along a shared corner ring."""
        return self.hinges_and_kind[1]

    @cached_property
    def rest_nodes(self) -> np.ndarray:
        """(n(3N+1), 3) rest shape: every layer the per-layer rest shape at h0 (r0, rho0)."""
        d = self.design
        r0, rho0 = self.layer.prescribed_radii(d.h0)
        one = self.layer.nodes(d.h0, r0, rho0)[: 4 * self.n]
        X = np.zeros((self.n_nodes, 3))
        for j in range(self.N):
            X[self.layer_map(j)] = one + np.array([0.0, 0.0, j * d.h0])
        return X

    def counts(self) -> dict:
        """Node, bar, hinge and facet counts."""
        return dict(
            n_nodes=self.n_nodes,
            n_bars=len(self.bars),
            n_hinges=len(self.hinges),
            n_ring_creases=int(self.ring_crease.sum()),
            n_facets=len(self.facets),
        )
