"""Contact surfaces the ball's candidates can touch, as the gap function of the contact pair.

g_i = phi0_i + (C_ball u_ball)_i - (C_surface u_surface)_i, with C_ball the vertical displacement at the
candidate (the floor normal is e_z, eq. 2.22) and C_surface the surface's vertical displacement under the
candidate (zero for a rigid surface). phi0 is the initial distance along the normal. `RigidPlane`: the thesis's
floor; `FloorSurface`: the top face of a deformable floor, which is also the floor's side of the pair.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from mpi4py import MPI

from ..geometry.mesh import FloorTag
from . import ContactError


class RigidPlane:
    """The rigid floor z = height (thesis: z = -R, touched first by the south pole at t = 0)."""

    deformable = False

    def __init__(self, height: float):
        self.height = height

    def initial_gaps(self, r: npt.NDArray[np.float64], z: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """phi0_i = z_i - height (eq. 2.22: the distance to the floor at t = 0), m."""
        return z - self.height


def _lagrange_weights(nodes: npt.NDArray[np.float64], x: float) -> npt.NDArray[np.float64]:
    """The 1-D Lagrange basis through `nodes` evaluated at x: the trace of a P1 / P2 element's shape functions
    on a straight edge, parametrised by r (affine geometry). Sums to 1 (partition of unity)."""
    w = np.ones(len(nodes))
    for k in range(len(nodes)):
        others = np.delete(nodes, k)
        w[k] = np.prod((x - others) / (nodes[k] - others))
    return w


class FloorSurface:
    """The deformable floor's top face as the floor's side of the contact pair with the ball's candidates: the
    plane z = top of a block, or the arc about the north pole of a spherical floor (its height under candidate i
    interpolated on its edges as the displacement is).

    Small displacements, frictionless: candidate i keeps its radius r_i, and the floor's part of its gap is the
    vertical displacement of the top face under it, interpolated on the top-face edge that contains r_i with the
    element's own shape functions (linear for P1, quadratic for P2):

        g_i = phi0_i + u_ball,z(i) - (N u_floor)_i,   (N u)_i = sum_k N_ik u_z(node k),   phi0_i = z_i - (N z)_i.

    So G_floor = -N, and the force of lambda_j on the floor is -lambda_j N_j^T e_z (the ball pushes down at r_j):
    F = G, the Delassus block G S^-1 G^T is symmetric positive semi-definite, and the contact work
    lambda . (G du) = (G^T lambda) . du. The interface is BallSide's (contact/pair.py: `n`, `lumped`,
    `gaps_from`, `gather_columns`, `unit_force`, `force_weights`), so solve/linear.py uses it unchanged; it is
    also the pair's surface (`initial_gaps`, `deformable`).

    Parallel: each top edge is claimed once, by the rank owning it, and its entries (candidate, node, weight)
    are shared with every rank (allgather of a few n entries); each rank applies the entries of the nodes it
    owns, and the candidate values are summed with one Allreduce. So a top node owned by another rank than the
    edge's (or than any candidate's) is handled like any other.

    Args:
        V: the floor's displacement space (vector Lagrange, block size 2, on the floor mesh); facet_tags: its
        facet tags; r: the candidates' radii (m, identical on all ranks: CandidateSet.r); tag: the top face's
        tag; vertical: the vertical component; bcs: Dirichlet conditions of the floor: a constrained vertical
        dof does not move, so its entries are dropped (it neither moves the gap nor takes the force).
    Attributes (identical on all ranks): n, top (m), radius (the top face's outer radius, m), rows,
    global_dofs, weights (the entries of N: candidate, global PETSc dof of the node's u_z, weight), reach (m:
    the outer end of the outermost top edge a candidate touches). Per rank: owned_rows, owned_dofs (local),
    owned_weights. Collective on V's communicator.
    """

    deformable = True
    lumped = True

    def __init__(self, V, facet_tags, r: npt.NDArray[np.float64], tag: int | None = None, vertical: int = 1,
                 bcs=None):
        tag = FloorTag.TOP if tag is None else tag
        msh = V.mesh
        comm = self.comm = msh.comm
        r = np.ascontiguousarray(r, dtype=np.float64)
        if comm.allreduce(not np.array_equal(comm.bcast(r, root=0), r), op=MPI.LOR):  # raised on every rank
            raise ContactError("FloorSurface: the candidates' radii differ between ranks")
        self.n = n = len(r)
        self.r = r
        tdim = msh.topology.dim
        fdim = tdim - 1
        msh.topology.create_connectivity(fdim, tdim)
        msh.topology.create_connectivity(tdim, fdim)
        f2c = msh.topology.connectivity(fdim, tdim)
        c2f = msh.topology.connectivity(tdim, fdim)
        bs = V.dofmap.index_map_bs
        imap = V.dofmap.index_map
        layout = V.dofmap.dof_layout
        xyz = V.tabulate_dof_coordinates()

        # the owned top edges: their nodes (local block indices) and the nodes' radii
        facets = facet_tags.find(int(tag))
        facets = facets[facets < msh.topology.index_map(fdim).size_local]
        edge_nodes = []
        for f in facets:
            cell = f2c.links(f)[0]
            local = int(np.flatnonzero(c2f.links(cell) == f)[0])
            closure = layout.entity_closure_dofs(fdim, local)
            edge_nodes.append(V.dofmap.cell_dofs(cell)[closure])
        n_per_edge = layout.num_entity_closure_dofs(fdim)
        edge_nodes = np.array(edge_nodes, dtype=np.int32).reshape(-1, n_per_edge)
        edge_r = xyz[edge_nodes, 0]
        edge_z = xyz[edge_nodes, 1]
        r_a, r_b = edge_r.min(axis=1, initial=np.inf), edge_r.max(axis=1, initial=-np.inf)
        z_lo = comm.allreduce(edge_z.min(initial=np.inf), op=MPI.MIN)
        z_hi = comm.allreduce(edge_z.max(initial=-np.inf), op=MPI.MAX)
        self.radius = comm.allreduce(r_b.max(initial=-np.inf), op=MPI.MAX)
        if not np.isfinite(self.radius):
            raise ContactError(f"FloorSurface: the floor has no facet tagged {int(tag)} (its top face)")
        # a flat top face (a block) keeps phi0 = z - top; a curved one (a spherical floor) takes the height of
        # the top edge under each candidate, interpolated like the displacement
        self.flat = z_hi - z_lo <= 1e-9 * max(self.radius, abs(z_hi))
        self.top = self.height = 0.5 * (z_lo + z_hi) if self.flat else z_hi
        self.top_under = np.zeros(n)  # the undeformed top face's height under each candidate, m

        # each candidate on one edge: r_a <= r_i < r_b, the outer end r_i = radius on the last edge
        on = (r_a[:, None] <= r[None, :]) & ((r[None, :] < r_b[:, None])
                                             | ((r_b[:, None] == self.radius) & (r[None, :] == self.radius)))
        claims = np.zeros(n, dtype=np.int64)
        rows, nodes, weights = [], [], []
        for i in np.flatnonzero(on.any(axis=0)):
            e = int(np.flatnonzero(on[:, i])[0])
            claims[i] = 1
            rows.append(np.full(n_per_edge, i))
            nodes.append(imap.local_to_global(edge_nodes[e].astype(np.int32)))
            weights.append(_lagrange_weights(edge_r[e], r[i]))
            self.top_under[i] = weights[-1] @ edge_z[e]
        comm.Allreduce(MPI.IN_PLACE, claims, op=MPI.SUM)
        comm.Allreduce(MPI.IN_PLACE, self.top_under, op=MPI.SUM)  # each candidate claimed once (checked below)
        if self.flat:
            self.top_under[:] = self.top
        if (claims == 0).any():
            missing = np.flatnonzero(claims == 0)
            if r[missing].max() > self.radius:
                raise ContactError(
                    f"{missing.size} of the ball's {n} contact candidates lie beyond the floor's radius "
                    f"{self.radius:.6g} m (the outermost at r = {r[missing].max():.6g} m): floor.radius must be "
                    "larger than the candidates' reach")
            raise ContactError(f"FloorSurface: candidates {missing.tolist()} are on no top edge of the floor")
        if (claims > 1).any():
            raise ContactError(f"FloorSurface: candidates {np.flatnonzero(claims > 1).tolist()} on two edges")

        def gathered(parts, dtype):
            local = np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype)
            return np.concatenate(comm.allgather(local))

        rows = gathered(rows, np.int64)
        gnodes = gathered(nodes, np.int64)
        weights = gathered(weights, np.float64)
        lo, hi = imap.local_range
        owned = (gnodes >= lo) & (gnodes < hi)
        local_dofs = (gnodes - lo) * bs + vertical
        keep = np.ones(len(rows), dtype=bool)
        if bcs:  # a clamped node does not move and its force goes into the support: drop its entries
            fixed = np.zeros(imap.size_local * bs, dtype=bool)
            for bc in bcs:
                dofs, first_ghost = bc.dof_indices()
                fixed[dofs[:first_ghost]] = True
            dropped = np.zeros(len(rows), dtype=np.int32)
            dropped[owned] = fixed[local_dofs[owned]]
            comm.Allreduce(MPI.IN_PLACE, dropped, op=MPI.MAX)
            keep = dropped == 0
        order = np.lexsort((gnodes, rows))
        order = order[keep[order]]
        self.rows = rows[order]
        self.global_dofs = gnodes[order] * bs + vertical
        self.weights = weights[order]
        mine = owned[order]
        self.owned_rows = self.rows[mine]
        self.owned_dofs = local_dofs[order][mine].astype(np.int32)
        self.owned_weights = self.weights[mine]
        self._starts = np.searchsorted(self.owned_rows, np.arange(n + 1))

        # the massless nodes: every node of the top edges that reach down to r <= r_max (one element past the
        # outermost candidate), both components, owned ones
        near = r_a <= r.max()
        reach = comm.allreduce(r_b[near].max(initial=-np.inf), op=MPI.MAX)
        self.reach = reach
        g_near = np.unique(gathered([imap.local_to_global(edge_nodes[near].ravel().astype(np.int32))], np.int64))
        own_near = g_near[(g_near >= lo) & (g_near < hi)] - lo
        self._massless = np.sort(np.concatenate([own_near * bs + c for c in range(bs)])).astype(np.int32)

        self._buf = np.zeros(n)
        self._out = np.zeros(n)

    # -- the pair's surface ------------------------------------------------------------------------------------
    def initial_gaps(self, r: npt.NDArray[np.float64], z: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """phi0_i = z_i - top(r_i) (eq. 2.22: the vertical distance to the undeformed top face at t = 0), m;
        `r` must be the candidates' radii this surface was built for."""
        if not np.array_equal(r, self.r):
            raise ContactError("FloorSurface.initial_gaps: not the candidates' radii it was built for")
        return z - self.top if self.flat else z - self.top_under

    # -- the side's interface (contact/pair.py BallSide) ------------------------------------------------------
    def values_at(self, u_local: npt.NDArray[np.float64], out: npt.NDArray[np.float64] | None = None):
        """N u: the floor's vertical displacement under each candidate (owned local array in, all ranks out).
        Collective."""
        self._buf[:] = 0.0
        np.add.at(self._buf, self.owned_rows, self.owned_weights * u_local[self.owned_dofs])
        out = self._out if out is None else out
        self.comm.Allreduce(self._buf, out)
        return out

    def gaps_from(self, u_local: npt.NDArray[np.float64], out: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """G u = -(N u): the floor's part of the gaps (the floor moving down opens them). Collective."""
        self.values_at(u_local, out)
        np.negative(out, out=out)
        return out

    def work_coordinates(self, du_local: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """F du = G du (lumped: the force acts along the gap's gradient). Collective."""
        return self.gaps_from(du_local, np.zeros(self.n))

    def gather_columns(self, Y_local: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """G Y for a dof matrix with one column per candidate (owned rows in, all ranks out). Collective."""
        Wl = np.zeros((self.n, Y_local.shape[1]))
        np.add.at(Wl, self.owned_rows, self.owned_weights[:, None] * Y_local[self.owned_dofs, :])
        W = np.zeros_like(Wl)
        self.comm.Allreduce(Wl, W)
        np.negative(W, out=W)
        return W

    def unit_force(self, j: int, rhs_local: npt.NDArray[np.float64]) -> None:
        """The nodal forces on the floor of lambda_j = 1 (owned entries): the ball pushing down at r_j,
        -N_j^T e_z = G_j^T."""
        rhs_local[:] = 0.0
        s = slice(self._starts[j], self._starts[j + 1])
        rhs_local[self.owned_dofs[s]] = -self.owned_weights[s]

    def add_forces(self, lam: npt.NDArray[np.float64], rhs_local: npt.NDArray[np.float64]) -> None:
        """rhs += G^T lambda: the nodal forces of the contact forces lambda (N, all ranks) on the floor."""
        np.add.at(rhs_local, self.owned_dofs, -self.owned_weights * lam[self.owned_rows])

    def force_weights(self) -> npt.NDArray[np.float64]:
        """w with the total upward force on the floor = w . lambda: -1 for each candidate (partition of unity),
        less the share of a clamped node."""
        return -np.bincount(self.rows, weights=self.weights, minlength=self.n)

    def massless_dofs(self) -> npt.NDArray[np.int32]:
        """Owned local dofs (both components) of the top-face nodes within the candidates' reach (r <= reach:
        the nodes of every top edge that starts at or inside the outermost candidate), for the redistributed
        mass (physics/forms.py lumped_mass)."""
        return self._massless.copy()
