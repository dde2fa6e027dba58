"""Geometry of one Yoshimura layer: nodes, bars, hinges, oriented facets, volume.

Layout (n-gon cross-section, paper Fig. 2C for n = 4; k = 0..n-1, k+1 taken mod n):

* ``a1_k`` (index k): bottom ring, radius R = L/(2 sin(pi/n)), angle 2 pi k/n, z = 0
* ``a2_k`` (n + k): middle ring, radius ``r``, angle 2 pi k/n + pi/n, half height
* ``a3_k`` (2n + k): top ring, like the bottom ring at height h
* ``m_k`` (3n + k): mid node of the middle-ring edge a2_k-a2_{k+1}, radius ``rho``,
  angle 2 pi (k+1)/n, half height
* auxiliary points (4n, 4n+1, 4n+2): bottom-ring centre, top-ring centre and the
  layer centre; only the volume tetrahedra use them (cap fans and common origin).

Per layer: 4n nodes, 10n bars, 6n facets, 8n hinges (every bar but the 2n end-ring
edges). Bending (eqs. 11-15) is parametrised by the layer's chord height ``h``
(distance between the ring centres) and its rotation ``psi = phi/N``: the layer axis
is a circular arc, the middle ring lies in the bisecting plane, and ring points at
lateral distance R on the bend's inner/outer side sit at h/2 -+ delta_l with
``delta_l = R sin(psi/2)`` (docs/model.md, "Bending").
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ocm.design import Design
from ocm.elements import Mesh

# facet and bar templates of sector k, as (ring, offset) node references
_A1, _A2, _A3, _M = 0, 1, 2, 3
BAR_TEMPLATE = [
    ((_A1, 0), (_A1, 1)),  # 0 bottom end-ring edge
    ((_A3, 0), (_A3, 1)),  # 1 top end-ring edge
    ((_A2, 0), (_M, 0)),  # 2 middle-ring half edge
    ((_M, 0), (_A2, 1)),  # 3 middle-ring half edge
    ((_A1, 0), (_A2, 0)),  # 4 lower diagonal
    ((_A1, 1), (_A2, 0)),  # 5 lower diagonal
    ((_A3, 0), (_A2, 0)),  # 6 upper diagonal
    ((_A3, 1), (_A2, 0)),  # 7 upper diagonal
    ((_M, 0), (_A1, 1)),  # 8 lower virtual crease
    ((_M, 0), (_A3, 1)),  # 9 upper virtual crease
]
FACET_TEMPLATE = [  # outward oriented (counter-clockwise seen from outside)
    ((_A1, 0), (_A1, 1), (_A2, 0)),
    ((_A1, 1), (_M, 0), (_A2, 0)),
    ((_A1, 1), (_A2, 1), (_M, 0)),
    ((_A3, 1), (_A3, 0), (_A2, 0)),
    ((_A2, 0), (_M, 0), (_A3, 1)),
    ((_M, 0), (_A2, 1), (_A3, 1)),
]
END_RING_BARS = (0, 1)


def hinges_from_facets(bars: np.ndarray, facets: np.ndarray, skip=()) -> np.ndarray:
    """Hinges (i, j, k, l) for every bar shared by two oriented facets.

    Facet (j, k, l) holds the crease as j -> k, facet (k, j, i) as k -> j, so a convex
    (outward) fold has theta < pi and a concave one theta > pi. Bars in ``skip`` and
    boundary bars (one facet) get no hinge.
    """
    owner = {}
    for f in facets:
        for c in range(3):
            owner[(int(f[c]), int(f[(c + 1) % 3]))] = int(f[(c + 2) % 3])
    skip = {tuple(sorted(map(int, b))) for b in skip}
    out = []
    for a, b in bars:
        a, b = int(a), int(b)
        if tuple(sorted((a, b))) in skip or (a, b) not in owner or (b, a) not in owner:
            continue
        out.append((owner[(b, a)], a, b, owner[(a, b)]))
    return np.array(out, dtype=int).reshape(-1, 4)


@dataclass(frozen=True)
class LayerGeometry:
    """The node layout and connectivity of one layer of a design."""

    design: Design

    @property
    def n(self) -> int:
        return self.design.n

    def index(self, ring: int, k: int) -> int:
        """Node index of ring ``ring`` (0 a1, 1 a2, 2 a3, 3 m), position k (mod n)."""
        return ring * self.n + k % self.n

    @cached_property
    def bars(self) -> np.ndarray:
        """(10n, 2) node pairs, sector by sector in BAR_TEMPLATE order."""
        return np.array(
            [[self.index(r, k + o) for r, o in pair] for k in range(self.n) for pair in BAR_TEMPLATE]
        )

    @cached_property
    def facets(self) -> np.ndarray:
        """(6n, 3) outward-oriented triangles."""
        return np.array(
            [[self.index(r, k + o) for r, o in tri] for k in range(self.n) for tri in FACET_TEMPLATE]
        )

    @cached_property
    def hinges(self) -> np.ndarray:
        """(8n, 4) hinges: every bar except the end-ring edges."""
        ends = [b for i, b in enumerate(self.bars) if i % len(BAR_TEMPLATE) in END_RING_BARS]
        return hinges_from_facets(self.bars, self.facets, skip=ends)

    @cached_property
    def caps(self) -> np.ndarray:
        """(2n, 4) volume tetrahedra closing the two end rings with fans from the ring centres."""
        n, cb, ct, o = self.n, 4 * self.n, 4 * self.n + 1, 4 * self.n + 2
        bottom = [(o, cb, self.index(_A1, k + 1), self.index(_A1, k)) for k in range(n)]
        top = [(o, ct, self.index(_A3, k), self.index(_A3, k + 1)) for k in range(n)]
        return np.array(bottom + top)

    @cached_property
    def mesh(self) -> Mesh:
        """Every element with weight one."""
        o = 4 * self.n + 2
        tets = np.vstack([np.column_stack([np.full(len(self.facets), o), self.facets]), self.caps])
        return Mesh(
            n_nodes=4 * self.n,
            bars=self.bars,
            hinges=self.hinges,
            tets=tets,
            bar_weight=np.ones(len(self.bars)),
            hinge_weight=np.ones(len(self.hinges)),
            tet_weight=np.ones(len(tets)),
        )

    @cached_property
    def symmetric_mesh(self) -> Mesh:
        """One representative per symmetry class of an axial (n-fold and mirror symmetric)
        state, weighted by the class size; equals :attr:`mesh` on such states (tested)."""
        n, full = self.n, self.mesh
        bar_rep = {0: 2 * n, 2: 2 * n, 4: 4 * n, 8: 2 * n}  # end ring, half edge, diagonal, virtual
        hinge_of_bar = {tuple(sorted(h[1:3])): i for i, h in enumerate(full.hinges)}
        hinge_rep = {hinge_of_bar[tuple(sorted(self.bars[b]))]: w for b, w in bar_rep.items() if b != 0}
        tet_rep = {0: 2 * n, 1: 4 * n, 6 * n: 2 * n}  # upright facet, split half, cap fan
        return Mesh(
            n_nodes=full.n_nodes,
            bars=full.bars[list(bar_rep)],
            hinges=full.hinges[list(hinge_rep)],
            tets=full.tets[list(tet_rep)],
            bar_weight=np.array(list(bar_rep.values()), float),
            hinge_weight=np.array(list(hinge_rep.values()), float),
            tet_weight=np.array(list(tet_rep.values()), float),
        )

    @cached_property
    def mirror_mesh(self) -> Mesh:
        """One representative per mirror pair of elements of a layer bent in the xz-plane with
        the pattern unrotated (beta = 0: the bending plane y = 0 is a symmetry plane), weighted
        by the pair size (2, or 1 for an element that is its own mirror image); equals
        :attr:`mesh` on such states (tested)."""
        full = self.mesh
        r, rho = self.prescribed_radii(self.design.h0)
        X = self.nodes(self.design.h0, r, rho, psi=0.1)
        Xm = X * np.array([1.0, -1.0, 1.0])
        dist = np.linalg.norm(X[:, None, :] - Xm[None, :, :], axis=-1)
        sigma = np.argmin(dist, axis=1)  # node p mirrors onto node sigma[p]
        if not np.allclose(dist[np.arange(len(X)), sigma], 0.0, atol=1e-12 * self.design.L_m):
            raise AssertionError("layer layout is not mirror symmetric about y = 0")

        def reps(elements, key):
            seen, rows, weights = {}, [], []
            for i, e in enumerate(elements):
                k, km = key(e), key(sigma[e])
                if km in seen:
                    weights[seen[km]] += 1.0
                    continue
                seen[k] = len(rows)
                rows.append(i)
                weights.append(1.0)
            return np.array(rows), np.array(weights)

        b, wb = reps(full.bars, frozenset)
        h, wh = reps(full.hinges, lambda e: frozenset(e[1:3]))
        t, wt = reps(full.tets, frozenset)
        return Mesh(n_nodes=full.n_nodes, bars=full.bars[b], hinges=full.hinges[h], tets=full.tets[t],
                    bar_weight=wb * full.bar_weight[b], hinge_weight=wh * full.hinge_weight[h],
                    tet_weight=wt * full.tet_weight[t])

    @cached_property
    def pattern_lengths(self) -> np.ndarray:
        """Bar lengths in the flat crease pattern (m), per bar of :attr:`bars`."""
        d = self.design
        per_type = [d.L_m, d.L_m, d.L_m / 2, d.L_m / 2] + [d.side] * 4 + [d.tri_height] * 2
        return np.tile(per_type, self.n)

    # --- coordinates ----------------------------------------------------------------
    @cached_property
    def _local(self):
        """Unit in-plane vectors and (tau, radius-kind) of every point.

        ``tau`` is the fraction of the layer arc at which the point's ring lies (0, 1/2,
        1); ``kind`` says which radius scales it: 0 R (end rings), 1 r, 2 rho, 3 none.
        """
        n = self.n
        k = np.arange(n)
        ang = {
            _A1: 2 * np.pi * k / n,
            _A2: 2 * np.pi * k / n + np.pi / n,
            _A3: 2 * np.pi * k / n,
            _M: 2 * np.pi * (k + 1) / n,
        }
        unit = np.zeros((4 * n + 3, 3))
        tau = np.zeros(4 * n + 3)
        kind = np.full(4 * n + 3, 3)
        for ring, t, kd in ((_A1, 0.0, 0), (_A2, 0.5, 1), (_A3, 1.0, 0), (_M, 0.5, 2)):
            sl = slice(ring * n, ring * n + n)
            unit[sl, 0], unit[sl, 1] = np.cos(ang[ring]), np.sin(ang[ring])
            tau[sl], kind[sl] = t, kd
        tau[4 * n + 1], tau[4 * n + 2] = 1.0, 0.5
        return unit, tau, kind

    def frame_offsets(self, psi, beta: float = 0.0):
        """Arc-frame data of a layer bent by ``psi`` toward +x (beta: pattern rotation).

        Returns per point ``w`` (..., np, 3), with the position of the ring centre = h * w,
        and the rotated in-plane unit vectors ``u`` (..., np, 3). (The compiled bending
        kernel, ``ocm.kernels._bent_state``, builds the same coordinates with their
        derivatives along the bending path.)
        """
        unit, tau, _ = self._local
        c, s = np.cos(beta), np.sin(beta)
        unit = unit @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # rotate by -beta
        psi = np.asarray(psi, float)[..., None]
        is_top, is_mid = tau == 1.0, tau == 0.5
        zeros = np.zeros_like(psi * tau)
        # ring-centre direction w(psi): top (sin psi/2, 0, cos psi/2), middle (tan(psi/4)/2, 0, 1/2)
        wx = np.where(is_top, np.sin(psi / 2), np.where(is_mid, np.tan(psi / 4) / 2, 0.0)) + zeros
        wz = np.where(is_top, np.cos(psi / 2), np.where(is_mid, 0.5, 0.0)) + zeros
        w = np.stack([wx, zeros, wz], -1)
        # in-plane vectors rotated about y by t = tau psi
        t = tau * psi
        ux, uy = unit[:, 0], unit[:, 1]
        u = np.stack([ux * np.cos(t), uy + zeros, -ux * np.sin(t)], -1)
        return w, u

    def radii(self, r, rho):
        """Radius of every point (..., np): R, r, rho or 0 for the auxiliary points."""
        _, _, kind = self._local
        r, rho = np.broadcast_arrays(np.asarray(r, float), np.asarray(rho, float))
        table = np.stack([np.full_like(r, self.design.ring_radius), r, rho, np.zeros_like(r)], -1)
        return table[..., kind]

    def nodes(self, h, r, rho, psi=0.0, beta: float = 0.0):
        """Point coordinates (..., 4n+3, 3) of a layer of chord height h bent by psi."""
        w, u = self.frame_offsets(psi, beta)
        return np.asarray(h, float)[..., None, None] * w + self.radii(r, rho)[..., None] * u

    def prescribed_radii(self, h):
        """The documented kinematic path: diagonals and middle half-edges at their pattern
        lengths (closed form). Returns (r, rho); also the rest shape at h0."""
        d = self.design
        h = np.asarray(h, float)
        R, c, s = d.ring_radius, np.cos(np.pi / d.n), np.sin(np.pi / d.n)
        r = R * c + np.sqrt(np.maximum(d.tri_height**2 - h**2 / 4, 0.0))
        rho = r * c + np.sqrt(np.maximum(d.L_m**2 / 4 - (r * s) ** 2, 0.0))
        return r, rho

    def section_volume(self, h, r, rho):
        """Volume of an axial state by Simpson's rule on horizontal sections (exact: each
        section is a polygon whose vertices move linearly with z, so its area is
        quadratic in z). Independent of the tetrahedral decomposition; for tests."""
        X = self.nodes(h, r, rho)
        n = self.n
        k = np.arange(n)
        # lower half: edges from the bottom ring to the middle level, in circumferential order
        lower = np.stack(
            [np.stack([self.index(_A1, i), self.index(_A2, i)], -1) for i in k]
            + [np.stack([self.index(_A1, i + 1), self.index(_A2, i)], -1) for i in k]
            + [np.stack([self.index(_A1, i + 1), self.index(_M, i)], -1) for i in k]
        )
        order = np.ravel(np.column_stack([k, n + k, 2 * n + k]))
        lower = lower[order]

        def area(t):  # polygon at fraction t of the half height
            p = (1 - t) * X[..., lower[:, 0], :2] + t * X[..., lower[:, 1], :2]
            x, y = p[..., 0], p[..., 1]
            return 0.5 * np.sum(x * np.roll(y, -1, -1) - np.roll(x, -1, -1) * y, -1)

        half = np.asarray(h, float) / 2
        return 2 * half / 6 * (area(0.0) + 4 * area(0.5) + area(1.0))  # two mirror halves
