"""The PBDS tree: task manifolds on the nodes, task maps on the edges, leaf
tasks anywhere (paper Sec. 3, Fig. 2b).

One pass evaluates the whole tree. Every node accumulates, in its own
coordinates, the normal equations of the weighted least-squares pullback

    A = sum_i J_i^T W_i J_i,   B = sum_i J_i^T W_i b_i           (Eq. 8)

over its leaf tasks (each task's ``accumulate`` adds its term in place),
then passes them to its parent through its edge map
f (Jacobian J_f, velocity product Jdot_f xd) by the chain rule:

    A_parent += J_f^T A J_f,   B_parent += J_f^T (B - A Jdot_f xd_parent).

This is exactly the flat sum of Eq. 8 over the composed root-to-leaf maps
(the composed b_i is the child's b_i minus J_leaf Jdot_f xd), so a tree of any
depth gives the same root acceleration xdd = A^+ B as its flattened form.
A node's own flowing DS is its subtree solved as if it were the root.

Rank deficiency: a well-conditioned A is solved directly (its condition
number is certified below 1e10 by the bound tr(A) tr(A^-1), which lies
between cond(A) and n^2 cond(A); by Cholesky,
:func:`~drake_pbds.core.linalg.spd_solve`). Otherwise ``A^+`` is the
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

import functools

import numpy as np

from drake_pbds.core.compiled import compiled
from drake_pbds.core.linalg import RCOND, add_terms, pullback, spd_solve


class TaskParameters(dict):
    """Overrides of task parameters, by task name:
    ``TaskParameters({"attractor": {"goal": [0.5, 0.2, 0.6]}})``. What each
    task takes is its ``parameter_names``; a task left out keeps its
    defaults. The value type of the PBDS block's ``task_parameters`` input.
    """


def solve_psd(A: np.ndarray, B: np.ndarray, solve=None) -> np.ndarray:
    """Least-squares solution of A x = B for symmetric PSD A (minimum norm
    when A is singular): A^-1 B when A is certified well conditioned, by the
    bound tr(A) tr(A^-1) < 1 / RCOND (for SPD A it lies between cond(A) and
    n^2 cond(A); a singular A gives inf, nan or a negative trace), else
    :func:`pinv_solve`. ``solve``: :func:`~drake_pbds.core.linalg.spd_solve`
    as looked up (a tree does it when built; None: looked up now)."""
    x, ok = (solve or compiled(spd_solve))(A, B, RCOND)
    return x if ok else pinv_solve(A, B)


def pinv_solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Pseudo-inverse solution: eigenvalues below 1e-10 * max are dropped."""
    w, V = np.linalg.eigh(A)
    top = w[-1]
    if not top > 0.0:
        return np.zeros_like(B)
    inv = np.where(w > RCOND * top, 1.0 / np.where(w > 0.0, w, 1.0), 0.0)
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

    def __init__(self, root_manifold, root_name: str = "q"):
        self.root = Node(root_name, root_manifold)
        self._nodes = {root_name: self.root}
        self._tasks: dict = {}
        self._defaults: dict = {}  # task name -> its default parameters
        self._plans: dict = {}  # (start node, tracked names) -> its _Plan
        n = root_manifold.dim
        self._root_J, self._root_jdv = np.eye(n), np.zeros(n)  # the root w.r.t. itself
        # the kernels, looked up once, as the tasks and maps do
        self._pullback = compiled(pullback)
        self._spd_solve = compiled(spd_solve)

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
        self._plans.clear()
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
        self._plans.clear()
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
        plan = self._plan(self.root, track)
        states, edges = plan.states(state)
        A, B = self._accumulate(plan, states, edges, parameters or self._defaults)
        qdd = solve_psd(A[0], B[0], self._spd_solve)
        # J, Jdot*v w.r.t. the root, composed along the paths to the tracked nodes
        to_root = [(self._root_J, self._root_jdv)] + [None] * (len(states) - 1)
        for i in plan.composed:
            parent = plan.parents[i]
            J, jdv = edges[i]
            if parent == 0:
                to_root[i] = J, jdv
            else:
                J_parent, jdv_parent = to_root[parent]
                to_root[i] = J @ J_parent, J @ jdv_parent + jdv
        out = {}
        for i in plan.tracked:
            s = states[i]
            xdd = qdd if i == 0 else solve_psd(A[i], B[i], self._spd_solve)
            out[plan.nodes[i].name] = NodeResult(s.x, s.xd, s.chart, xdd, *to_root[i], A[i], B[i])
        return TreeResult(qdd, out)

    def node_acceleration(self, name: str, x, xd, chart=None, parameters=None):
        """The node's own flowing DS at (x, xd): its subtree solved as root."""
        node = self.node(name)
        state = _node_state(node, np.asarray(x, float), np.asarray(xd, float), chart)
        plan = self._plan(node)
        A, B = self._accumulate(plan, *plan.states(state), parameters or self._defaults)
        return solve_psd(A[0], B[0], self._spd_solve), state.chart

    def energy(self, name: str, x, xd, chart=None, parameters=None, robot=None) -> float:
        """Sum of the weighted task energies of the subtree at ``name``
        (``robot`` as for :meth:`evaluate`, at the root)."""
        node = self.node(name)
        state = _node_state(node, np.asarray(x, float), np.asarray(xd, float), chart)
        if robot is not None:
            robot.set_state(state.x, state.xd)
            state.robot = robot
        params = parameters or self._defaults
        plan = self._plan(node)
        e = 0.0
        for each, each_state in zip(plan.nodes, plan.states(state)[0]):
            for task in each.tasks:
                if not hasattr(task, "energy"):
                    raise ValueError(f"PBDS tree: task {task.name!r} has no energy (its W is "
                                     "not w H)")
                e += task.energy(each_state, params[task.name])
        return e

    def _plan(self, start: Node, track=()) -> "_Plan":
        """The :class:`_Plan` of ``start``'s subtree with the nodes named in
        ``track`` tracked, made once per tree shape."""
        key = (start.name, tuple(track))
        plan = self._plans.get(key)
        if plan is None:
            plan = self._plans[key] = _Plan(start, [self.node(name) for name in key[1]])
        return plan

    def _accumulate(self, plan, states, edges, params):
        """Every node's normal equations (A, B) in its coordinates, its
        subtree's pulled back into it (the plan's node order)."""
        A, B = [], []
        for (m, tasks), state in zip(plan.tasks, states):
            Ai, Bi = self._node_equations(m, tasks, state, params)
            A.append(Ai)
            B.append(Bi)
        pullback = self._pullback
        for child, parent in plan.pullbacks:  # A and B are this call's own arrays: in place
            J, jdv = edges[child]
            pullback(A[parent], B[parent], J, A[child], B[child], jdv)
        return A, B

    @staticmethod
    def _node_equations(m: int, tasks, state, params):
        """(A, B) of Eq. 8 over a node's own ``tasks`` (the plan's (name,
        accumulate) of each) at ``state``, ``m`` the node's dimension: each
        task's accumulate adds its term in place."""
        A, B = np.zeros((m, m)), np.zeros(m)
        for name, accumulate in tasks:
            accumulate(A, B, state, params[name])
        return A, B


class _Plan:
    """The evaluation order of the subtree at ``start``, fixed until the
    tree changes, so that an evaluation is loops over it (no recursion).

    ``nodes`` in pre-order (a parent before its children), ``parents`` the
    index of each one's parent (-1 for ``start``), ``pullbacks`` the
    (child, parent) index pairs in post-order (a child is pulled back once
    its subtree is, siblings in order: the sums of a depth-first pass),
    ``composed`` the nodes (``start`` excluded) whose Jacobian w.r.t. the
    root is needed: the ``tracked`` ones and their ancestors, in pre-order;
    ``tasks`` per node its dimension and its tasks' (name, accumulate),
    looked up once (:func:`_accumulator`).
    """

    def __init__(self, start: Node, tracked: list):
        nodes, parents, pullbacks = [], [], []

        def visit(node, parent):
            i = len(nodes)
            nodes.append(node)
            parents.append(parent)
            for child in node.children:
                pullbacks.append((visit(child, i), i))
            return i

        visit(start, -1)
        index = {node.name: i for i, node in enumerate(nodes)}
        composed = set()
        for node in tracked:
            while node is not start:
                composed.add(index[node.name])
                node = node.parent
        self.nodes, self.parents, self.pullbacks = tuple(nodes), tuple(parents), tuple(pullbacks)
        self.composed = tuple(sorted(composed))
        self.tracked = tuple(index[node.name] for node in tracked)
        self._pushes = tuple(_push(node) for node in nodes[1:])
        self.tasks = tuple((node.manifold.dim, tuple(
            (task.name, _accumulator(task)) for task in node.tasks))
            for node in nodes)

    def states(self, state) -> tuple:
        """(every node's state, its edge's (J, Jdot*v); None for ``start``)
        with ``start`` at ``state``."""
        states, edges = [state], [None]
        for parent, push in zip(self.parents[1:], self._pushes):
            child, J, jdv = push(states[parent])
            states.append(child)
            edges.append((J, jdv))
        return states, edges


def _accumulator(task):
    """The task's ``accumulate``; for an object with ``terms`` alone (not a
    :class:`~drake_pbds.core.tasks.Task`), its terms summed
    (:func:`~drake_pbds.core.linalg.add_terms`), as Task's own accumulate
    does."""
    accumulate = getattr(task, "accumulate", None)
    if accumulate is not None:
        return accumulate
    return functools.partial(_sum_terms, task.terms)


def _sum_terms(terms, A, B, state, p):
    add_terms(A, B, *terms(state, p))


def _push(node: Node):
    """parent state -> (``node``'s state, J, Jdot*v) through its map (in
    the node's chart when it forces one: read at each call, it may change)."""
    task_map = node.map
    if hasattr(task_map, "evaluate_state"):  # the map makes its value's state
        return lambda state: task_map.evaluate_state(state, node.chart)
    manifold = node.manifold

    def push(state):
        y, J, jdv, chart = task_map.evaluate(state, node.chart)
        return manifold.state(y, J @ state.xd, chart), J, jdv
    return push


def _node_state(node: Node, x, xd, chart):
    if node.manifold.has_charts:
        chart = node.chart if chart is None else chart
        if chart is None:
            raise ValueError(f"PBDS tree: node {node.name!r} is on {node.manifold}, which has "
                             "charts: give its chart")
    return node.manifold.state(x, xd, chart)
