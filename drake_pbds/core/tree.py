"""The PBDS tree: task manifolds on the nodes, task maps on the edges, leaf
tasks anywhere (paper Sec. 3, Fig. 2b).

One pass evaluates the whole tree. Every node accumulates, in its own
coordinates, the normal equations of the weighted least-squares pullback

    A = sum_i J_i^T W_i J_i,   B = sum_i J_i^T W_i b_i           (Eq. 8)

over its leaf tasks, then passes them to its parent through its edge map
f (Jacobian J_f, velocity product Jdot_f xd) by the chain rule:

    A_parent += J_f^T A J_f,   B_parent += J_f^T (B - A Jdot_f xd_parent).

This is exactly the flat sum of Eq. 8 over the composed root-to-leaf maps
(the composed b_i is the child's b_i minus J_leaf Jdot_f xd), so a tree of any
depth gives the same root acceleration xdd = A^+ B as its flattened form.
A node's own flowing DS is its subtree solved as if it were the root.

Rank deficiency: a well-conditioned A is solved directly (its condition
number is certified below 1e10 by the bound tr(A) tr(A^-1), which lies
between cond(A) and n^2 cond(A); by Cholesky in a compiled kernel, or
through ``pydrake.math.inv`` without numba). Otherwise ``A^+`` is the
pseudo-inverse through the eigen-decomposition of A, with eigenvalues below
1e-10 * max dropped: the minimum-norm least-squares acceleration, i.e.
directions no task constrains get zero coordinate acceleration (for the
conformal metrics used here this is also minimum-norm in the node's metric).
Add a joint damping/posture task at the root to make A full rank.

Task parameters (goals, obstacles, gains) are arguments of an evaluation:
``resolve(TaskParameters)`` checks overrides by task name once and gives the
mapping ``evaluate`` takes; without it every task uses its defaults. Task
names are unique in a tree for that reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import inv as drake_inv

from drake_pbds.core.kernels import compiled

_RCOND = 1e-10


_kernel = compiled  # a kernel of core/kernels.py, or None (memoized there)


class TaskParameters(dict):
    """Overrides of task parameters, by task name:
    ``TaskParameters({"attractor": {"goal": [0.5, 0.2, 0.6]}})``. What each
    task takes is its ``parameter_names``; a task left out keeps its
    defaults. The value type of the PBDS block's ``task_parameters`` input.
    """


def solve_psd(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Least-squares solution of A x = B for symmetric PSD A (minimum norm
    when A is singular): A^-1 B when A is certified well conditioned, by the
    bound tr(A) tr(A^-1) < 1e10 (for SPD A it lies between cond(A) and
    n^2 cond(A); a singular A gives inf, nan or a negative trace), else
    :func:`pinv_solve`. Compiled (core/kernels.py ``spd_solve``, by
    Cholesky) when numba is there; otherwise Drake's inverse."""
    kernel = _kernel("spd_solve")
    if kernel is not None:
        x, ok = kernel(A, B, _RCOND)
        return x if ok else pinv_solve(A, B)
    # A is symmetric: its transpose is a Fortran-ordered view, which Drake's
    # binding takes without a copy (numpy.linalg's wrappers cost ~2x more)
    Ainv = drake_inv(A.T)
    if 0.0 < A.trace() * Ainv.trace() < 1.0 / _RCOND:
        return Ainv @ B
    return pinv_solve(A, B)


def pinv_solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Pseudo-inverse solution: eigenvalues below 1e-10 * max are dropped."""
    w, V = np.linalg.eigh(A)
    top = w[-1]
    if not top > 0.0:
        return np.zeros_like(B)
    inv = np.where(w > _RCOND * top, 1.0 / np.where(w > 0.0, w, 1.0), 0.0)
    return V @ (inv * (V.T @ B))


class Node:
    """A task manifold in the tree; ``chart`` forces one chart (None: auto)."""

    def __init__(self, name: str, manifold, task_map=None, parent=None, chart=None):
        self.name, self.manifold, self.map, self.parent = name, manifold, task_map, parent
        self.chart = chart
        self.children: list[Node] = []
        self.tasks: list = []

    def __repr__(self) -> str:
        return f"Node({self.name!r}, {self.manifold})"


@dataclass
class NodeResult:
    """What the QP and the loggers need of one node after an evaluation.

    ``x, xd`` local coordinates (``chart`` for spheres); ``xdd`` the node's own
    flowing DS; ``J, Jdot_qd`` the node's Jacobian and velocity product with
    respect to the root; ``A, B`` its accumulated normal equations.
    """

    x: np.ndarray
    xd: np.ndarray
    chart: int | None
    xdd: np.ndarray
    J: np.ndarray
    Jdot_qd: np.ndarray
    A: np.ndarray
    B: np.ndarray


@dataclass
class TreeResult:
    qdd: np.ndarray
    nodes: dict


class PbdsTree:
    """A PBDS tree rooted at ``root_manifold`` (the configuration space)."""

    def __init__(self, root_manifold, root_name: str = "Q"):
        self.root = Node(root_name, root_manifold)
        self._nodes = {root_name: self.root}
        self._tasks: dict = {}
        self._defaults: dict = {}  # task name -> its default parameters
        self._paths: dict = {}
        n = root_manifold.dim
        self._root_J, self._root_jdv = np.eye(n), np.zeros(n)  # the root w.r.t. itself

    # -- construction -------------------------------------------------------
    def node(self, name: str) -> Node:
        try:
            return self._nodes[name]
        except KeyError:
            raise ValueError(f"PBDS tree: no node named {name!r} (have {sorted(self._nodes)})")

    @property
    def nodes(self) -> dict:
        return dict(self._nodes)

    def add_node(self, name: str, parent: str, task_map, chart=None) -> Node:
        """Add the child ``name`` of ``parent`` reached through ``task_map``."""
        if name in self._nodes:
            raise ValueError(f"PBDS tree: node name {name!r} is already used")
        p = self.node(parent)
        if not task_map.domain.same_as(p.manifold):
            raise ValueError(
                f"PBDS tree: map to {name!r} has domain {task_map.domain} but its parent "
                f"{parent!r} is {p.manifold}"
            )
        if chart is not None and not task_map.codomain.has_charts:
            raise ValueError(f"PBDS tree: chart={chart!r} given for node {name!r}, whose "
                             f"manifold {task_map.codomain} has no charts")
        n = Node(name, task_map.codomain, task_map, p, chart)
        p.children.append(n)
        self._nodes[name] = n
        self._paths.clear()
        return n

    def add_task(self, node: str, task) -> None:
        """Attach a leaf task to ``node``; its map must start at that node."""
        n = self.node(node)
        if not task.map.domain.same_as(n.manifold):
            raise ValueError(
                f"PBDS tree: task {task.name!r} has domain {task.map.domain} but node "
                f"{node!r} is {n.manifold}"
            )
        if task.name in self._defaults:
            raise ValueError(f"PBDS tree: task name {task.name!r} is already used (task "
                             "parameters are given by name)")
        n.tasks.append(task)
        # a task without parameters (any object with map, name, terms) gets None
        self._defaults[task.name] = getattr(task, "defaults", None)
        self._tasks[task.name] = task

    @property
    def tasks(self) -> dict:
        """Every task of the tree, by name."""
        return dict(self._tasks)

    def resolve(self, overrides=None) -> dict:
        """The parameters of every task (by name) with ``overrides`` (a
        :class:`TaskParameters` or mapping, task name -> {parameter: value})
        applied; ValueError for an unknown task or parameter or a bad value."""
        params = dict(self._defaults)
        for name, values in (overrides or {}).items():
            if name not in self._tasks:
                raise ValueError(f"PBDS tree: task parameters for {name!r}, which is not a "
                                 f"task of this tree (have {sorted(self._tasks)})")
            task = self._tasks[name]
            if not hasattr(task, "resolve"):
                raise ValueError(f"PBDS tree: task {name!r} takes no parameters")
            params[name] = task.resolve(values)
        return params

    # -- evaluation ---------------------------------------------------------
    def evaluate(self, x, xd, chart=None, track=(), parameters=None, robot=None) -> TreeResult:
        """Root acceleration (Eq. 8 on the tree) and the tracked nodes' results.

        ``parameters``: from :meth:`resolve` (None: the defaults). ``robot``:
        the :class:`~drake_pbds.core.robot.ModelWorkspace` the maps out of
        the configuration space query, set here to (x, xd) (None for trees
        without a robot).
        """
        x = np.asarray(x, float)
        xd = np.asarray(xd, float)
        state = _node_state(self.root, x, xd, chart)
        if robot is not None:
            robot.set_state(x, xd)
            state.robot = robot
        out: dict = {}
        A, B = self._accumulate(self.root, state, self._root_J, self._root_jdv,
                                self._tracking(track), out, parameters or self._defaults)
        qdd = solve_psd(A, B)
        if self.root.name in out:
            out[self.root.name].xdd = qdd
        return TreeResult(qdd, out)

    def node_acceleration(self, name: str, x, xd, chart=None, parameters=None):
        """The node's own flowing DS at (x, xd): its subtree solved as root."""
        node = self.node(name)
        state = _node_state(node, np.asarray(x, float), np.asarray(xd, float), chart)
        A, B = self._accumulate(node, state, None, None, self._tracking(()), {},
                                parameters or self._defaults)
        return solve_psd(A, B), state.chart

    def energy(self, name: str, x, xd, chart=None, parameters=None, robot=None) -> float:
        """Sum of the weighted task energies of the subtree at ``name``
        (``robot`` as for :meth:`evaluate`, at the root)."""
        node = self.node(name)
        state = _node_state(node, np.asarray(x, float), np.asarray(xd, float), chart)
        if robot is not None:
            robot.set_state(state.x, state.xd)
            state.robot = robot
        return _energy(node, state, parameters or self._defaults)

    def _accumulate(self, node, state, J_root, jdv_root, track, out, params):
        """Normal equations (A, B) of ``node``'s subtree in its coordinates.

        ``J_root, jdv_root`` (the node's J and Jdot*qd w.r.t. the root) are
        only composed along paths to tracked nodes (``None`` elsewhere);
        ``track`` is (tracked names, names on their paths from the root).
        """
        terms = [task.terms(state, params[task.name]) for task in node.tasks]
        diagonal = [t for t in terms if t[1].ndim == 1]
        normal_equations = _kernel("normal_equations")
        if diagonal and normal_equations is not None:  # compiled: one call for all
            Js, Ws, bs = zip(*diagonal)
            # one memory layout, so that the kernel indexes one tuple type
            A, B = normal_equations(tuple(J if J.flags.c_contiguous else np.ascontiguousarray(J)
                                          for J in Js), Ws, bs)
        elif len(diagonal) > 1:  # one product for all diagonal-weight tasks
            Js, Ws, bs = zip(*diagonal)
            J = np.concatenate(Js)
            JW = J.T * np.concatenate(Ws)
            A = JW @ J
            B = JW @ np.concatenate(bs)
        elif diagonal:
            J, W, b = diagonal[0]
            JW = J.T * W
            A, B = JW @ J, JW @ b
        else:
            m = node.manifold.dim
            A, B = np.zeros((m, m)), np.zeros(m)
        for J, W, b in terms:
            if W.ndim == 2:
                JW = J.T @ W
                A += JW @ J
                B += JW @ b
        for child in node.children:
            y, J, jdv, chart = child.map.evaluate(state, child.chart)
            cstate = child.manifold.state(y, J @ state.xd, chart)
            if J_root is None or child.name not in track[1]:
                cJ = cjdv = None
            elif node is self.root:
                cJ, cjdv = J, jdv
            else:
                cJ, cjdv = J @ J_root, J @ jdv_root + jdv
            Ac, Bc = self._accumulate(child, cstate, cJ, cjdv, track, out, params)
            # A and B are this call's own arrays: accumulate in place
            pullback = _kernel("pullback")
            if pullback is not None:
                pullback(A, B, J, Ac, Bc, jdv)
            else:
                Jt = J.T
                A += Jt @ Ac @ J
                B += Jt @ (Bc - Ac @ jdv)
        if node.name in track[0]:
            xdd = solve_psd(A, B) if node is not self.root else None
            out[node.name] = NodeResult(state.x, state.xd, state.chart, xdd, J_root, jdv_root, A, B)
        return A, B

    def _tracking(self, track) -> tuple:
        """(tracked names, names of the tracked nodes and all their
        ancestors), cached per ``track``."""
        key = tuple(track)
        paths = self._paths.get(key)
        if paths is None:
            names = set()
            for name in key:
                n = self.node(name)
                while n is not None:
                    names.add(n.name)
                    n = n.parent
            paths = self._paths[key] = (frozenset(key), frozenset(names))
        return paths


def _node_state(node: Node, x, xd, chart):
    if node.manifold.has_charts:
        chart = node.chart if chart is None else chart
        if chart is None:
            raise ValueError(f"PBDS tree: node {node.name!r} is on {node.manifold}, which has "
                             "charts: give its chart")
    return node.manifold.state(x, xd, chart)


def _energy(node: Node, state, params) -> float:
    e = 0.0
    for task in node.tasks:
        if not hasattr(task, "energy"):
            raise ValueError(f"PBDS tree: task {task.name!r} has no energy (its W is not w H)")
        e += task.energy(state, params[task.name])
    for child in node.children:
        y, J, _, chart = child.map.evaluate(state, child.chart)
        e += _energy(child, child.manifold.state(y, J @ state.xd, chart), params)
    return e
