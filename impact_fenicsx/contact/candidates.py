"""The candidate contact nodes of the ball: the nodes of its CONTACT arc, numbered globally by radius.

Every rank holds the same n candidate values (radii, heights, gaps, forces): a dof vector's candidate values
are gathered with one Allreduce, and only candidate dofs cross ranks. Collective on the mesh's communicator.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from dolfinx import fem
from mpi4py import MPI

from . import ContactError


class CandidateSet:
    """The candidate nodes of a body's contact facets, in the order of their radius (then height, x, y).

    Attributes (identical on all ranks): n (count), r (distance from the z axis), z, x, y (reference
    coordinates, m); per rank: local_dofs
    (owned vertical dofs) and slots (their global candidate numbers). Collective on comm.

    Args:
        V: the body's displacement space; facets: its contact facets; vertical: the vertical component.
    """

    def __init__(self, V: fem.FunctionSpace, facets: np.ndarray, vertical: int = 1):
        msh = V.mesh
        self.comm = msh.comm
        fdim = msh.topology.dim - 1
        bs = V.dofmap.index_map_bs
        dofs = fem.locate_dofs_topological(V.sub(vertical), fdim, facets)
        n_owned = V.dofmap.index_map.size_local * bs
        dofs = np.sort(dofs[dofs < n_owned]).astype(np.int32)
        xyz = V.tabulate_dof_coordinates()[dofs // bs]
        if vertical == 1:  # the meridian plane: (r, z)
            mine = np.column_stack([xyz[:, 0], xyz[:, 1], xyz[:, 0], np.zeros(len(dofs))])
        else:  # 3D: r = the distance from the z axis, and the horizontal coordinates (x, y)
            mine = np.column_stack([np.hypot(xyz[:, 0], xyz[:, 1]), xyz[:, 2], xyz[:, 0], xyz[:, 1]])
        everyone = self.comm.allgather(mine)
        allrz = np.vstack(everyone) if everyone else np.zeros((0, 4))
        order = np.lexsort((allrz[:, 3], allrz[:, 2], allrz[:, 1], allrz[:, 0]))
        self.r = allrz[order, 0].copy()
        self.z = allrz[order, 1].copy()
        self.x = allrz[order, 2].copy()  # m, horizontal coordinates (x = r, y = 0 on the meridian plane)
        self.y = allrz[order, 3].copy()
        self.n = len(self.r)
        if self.n == 0:
            raise ContactError("no candidate contact node: the CONTACT arc of the mesh is empty")
        offsets = np.cumsum([0] + [len(e) for e in everyone])
        inverse = np.empty(self.n, dtype=np.int64)
        inverse[order] = np.arange(self.n)
        self.local_dofs = dofs
        self.slots = inverse[offsets[self.comm.rank]: offsets[self.comm.rank + 1]]
        self._buf = np.zeros(self.n)
        self._out = np.zeros(self.n)

    def gather(self, local_array: npt.NDArray[np.float64], out: npt.NDArray[np.float64] | None = None):
        """Candidate values of a dof vector (owned local array), on every rank. Collective."""
        self._buf[:] = 0.0
        self._buf[self.slots] = local_array[self.local_dofs]
        out = self._out if out is None else out
        self.comm.Allreduce(self._buf, out, op=MPI.SUM)
        return out

    def scatter(self, values: npt.NDArray[np.float64], local_array: npt.NDArray[np.float64]) -> None:
        """Put candidate values (identical on all ranks) into the owned entries of a dof vector's array."""
        local_array[self.local_dofs] = values[self.slots]

    def release_radii(self) -> npt.NDArray[np.float64]:
        """The contact radius when candidate i is the outermost one in contact: halfway to the next (m)."""
        spacing = np.diff(self.r)
        return np.append(self.r[:-1] + 0.5 * spacing, self.r[-1])
