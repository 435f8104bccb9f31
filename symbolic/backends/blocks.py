"""Shared program blocks: an arm's straight-line program (symbolic.spatial.program) emitted once per model.

Most functions of an arm need the same kinematics, composite-rigid-body and Newton-Euler definitions. Instead
of writing them out again in every function, the definitions that two or more functions need are grouped by
the set of functions that need them (definitions with the same set form one block), and each block becomes one
static C function, computed by every function that needs it. Every definition a function calls for is one it
needs: a block's users need all of it, because a definition that uses another is needed by every function the
other is needed by (so the blocks a block reads are those of strictly more functions: no cycles).

Blocks talk through a per-call workspace (a struct of doubles): the caller writes the values it provides (its
arguments, a solve's unknowns, its own definitions), a block writes the definitions other code reads. CSE runs
once per block, then per function over what remains (lowering.lower with the blocks' symbols as atoms).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ..derive.spec import FunctionSpec
from ..models.base import free_symbols
from .solves import solve_ops
from .lowering import (TEMP_PREFIX, Lowered, LoweredSolve, check_names, lower, needed_definitions,
                       split_solves, straight_line, topological)


@dataclass(frozen=True)
class Block:
    index: int
    assignments: tuple[tuple[sp.Symbol, sp.Expr], ...]  # after CSE, in order; the definitions keep their symbols
    defines: frozenset[sp.Symbol]  # the program definitions it computes
    reads: tuple[int, ...]  # blocks whose definitions it uses, ascending
    provided: tuple[sp.Symbol, ...]  # inputs its callers supply (not defined by any block)
    exports: tuple[sp.Symbol, ...]  # its definitions read outside it
    ops: int  # sympy count_ops of its assignments

    @property
    def name(self) -> str:
        return f"block{self.index}"


@dataclass(frozen=True)
class Plan:
    blocks: tuple[Block, ...]
    owner: dict  # definition symbol -> block index

    def fields(self) -> list[sp.Symbol]:
        """The workspace: every value written by one side and read by the other, in a fixed order."""
        seen, out = set(), []
        for b in self.blocks:
            for s in (*b.provided, *b.exports):
                if s not in seen:
                    seen.add(s)
                    out.append(s)
        return out


def _exprs(spec: FunctionSpec) -> list[sp.Expr]:
    out = [*spec.out, *[c.expr for c in spec.checks]]
    for sv in spec.solves:  # the lower triangle, as lowering.lower
        n = sv.matrix.shape[0]
        out += [sv.matrix[i, j] for i in range(n) for j in range(i + 1)] + list(sv.rhs)
    return out


def plan_blocks(specs: list[FunctionSpec], params: set[str]) -> Plan | None:
    """The blocks of the definitions that two or more functions need (None: no definition is shared);
    params: the model's parameter names (a block reads those from p itself)."""
    specs = [s for s in specs if s.template is None]
    needs, value, conflict = [], {}, set()
    for s in specs:
        defs = needed_definitions(s.program, _exprs(s))
        for sym, e in defs:
            if value.setdefault(sym, e) != e:
                conflict.add(sym)  # one symbol, two definitions (a function's own program): stays local
        needs.append(defs)
        # a symbol that is a function's argument or a solve's unknown is not one value: never in a block
        conflict |= {t for a in s.args for t in a.symbols} | {u for sv in s.solves for u in sv.unknowns}
    users: dict[sp.Symbol, set[int]] = {}
    order: dict[sp.Symbol, int] = {}
    for k, defs in enumerate(needs):
        for sym, _ in defs:
            users.setdefault(sym, set()).add(k)
            order.setdefault(sym, len(order))
    shared = {s for s, u in users.items() if len(u) >= 2 and s not in conflict}
    changed = True
    while changed:  # a definition that uses a local one is local too
        changed = False
        for s in list(shared):
            if any(t in value and t not in shared for t in free_symbols(value[s])):
                shared.discard(s)
                changed = True
    if not shared:
        return None
    groups: dict[frozenset, list[sp.Symbol]] = {}
    for s in sorted(shared, key=order.__getitem__):
        groups.setdefault(frozenset(users[s]), []).append(s)
    # blocks in dependency order (a block reads only blocks of strictly more users), ties by program position
    keys = sorted(groups, key=lambda g: (-len(g), order[groups[g][0]]))
    owner = {s: i for i, g in enumerate(keys) for s in groups[g]}
    reads = [sorted({owner[t] for s in groups[g] for t in free_symbols(value[s]) if t in shared} - {i})
             for i, g in enumerate(keys)]
    read_outside: set[sp.Symbol] = set()
    for defs, s in zip(needs, specs):
        for sym, e in defs:
            if sym not in shared:
                read_outside |= free_symbols(e) & shared
        for e in _exprs(s):
            read_outside |= free_symbols(sp.sympify(e)) & shared
    for i, g in enumerate(keys):
        for s in groups[g]:
            read_outside |= {t for t in free_symbols(value[s]) if t in shared and owner[t] != i}
    blocks = []
    for i, g in enumerate(keys):
        defs = [(s, value[s]) for s in groups[g]]
        repl, red = sp.cse([e for _, e in defs], symbols=sp.numbered_symbols(TEMP_PREFIX), optimizations=None,
                           order="canonical")
        assignments = straight_line(list(repl) + [(s, e) for (s, _), e in zip(defs, red)])
        inner = {a for a, _ in assignments}
        free = set().union(*[free_symbols(e) for _, e in assignments]) - inner
        provided = tuple(sorted((t for t in free if t not in shared and t.name not in params), key=lambda t: t.name))
        exports = tuple(s for s in groups[g] if s in read_outside)
        ops = sum(sp.count_ops(e) for _, e in assignments)
        blocks.append(Block(i, tuple(assignments), frozenset(groups[g]), tuple(reads[i]), provided, exports, ops))
    return Plan(tuple(blocks), owner)


@dataclass(frozen=True)
class Blocked:
    """A function lowered against the blocks: its own assignments (lowered.assignments), the solves, and the
    order in which they, and the calls of the blocks it needs, run."""

    lowered: Lowered
    sequence: tuple  # ("let", (symbol, expr)), ("call", block index), ("solve", LoweredSolve)

    def steps(self):
        return iter(self.sequence)

    @property
    def calls(self) -> list[int]:
        return [b for kind, b in self.sequence if kind == "call"]


def lower_blocked(spec: FunctionSpec, plan: Plan) -> Blocked:
    """CSE of what the function computes itself, the block definitions as atoms; then one schedule of its
    assignments, the block calls and the solves (each after what it reads)."""
    check_names(spec)
    shared = set(plan.owner)
    exprs = _exprs(spec)
    nout = len(spec.out) + len(spec.checks)
    local_program = tuple((s, e) for s, e in spec.program if s not in shared)
    # the blocks it calls: those its expressions and own definitions read, and what they read; the values it
    # provides them may be its own definitions, which may read further blocks: to a fixed point
    extra: list = []
    while True:
        defs = needed_definitions(local_program, [*exprs, *extra])
        calls, stack = set(), [plan.owner[t] for e in [*exprs, *[e for _, e in defs]]
                               for t in free_symbols(sp.sympify(e)) if t in shared]
        while stack:
            b = stack.pop()
            if b not in calls:
                calls.add(b)
                stack += plan.blocks[b].reads
        more = sorted({t for b in calls for t in plan.blocks[b].provided}, key=lambda t: t.name)
        if more == extra:
            break
        extra = more
    repl, red = sp.cse([e for _, e in defs] + exprs, symbols=sp.numbered_symbols(TEMP_PREFIX), optimizations=None,
                       order="canonical")
    repl = list(straight_line(list(repl) + [(s, e) for (s, _), e in zip(defs, red)])) if defs else list(repl)
    red = red[len(defs):]

    # levels: 0 = arguments and parameters, k = needs the unknowns of solve k
    level: dict = {}
    for k, sv in enumerate(spec.solves, 1):
        level.update({u: k for u in sv.unknowns})
    assigned = {s for s, _ in repl}
    block_level: dict[int, int] = {}

    def sym_level(t):
        if t in shared:
            return block_level[plan.owner[t]]
        return level.get(t, 0)

    # a topological order: each block after what it reads and the function's values it is provided with
    value = dict(repl)

    def deps(node):
        kind, key = node
        if kind == "b":
            b = plan.blocks[key]
            out = [("b", j) for j in b.reads] + [("a", t) for t in b.provided if t in assigned]
        else:
            fs = free_symbols(value[key])
            out = [("b", plan.owner[t]) for t in fs if t in shared] + [("a", t) for t in fs if t in assigned]
        return sorted(out, key=str)

    order = topological([("b", b) for b in sorted(calls)] + [("a", s) for s, _ in repl], deps)
    for kind, key in order:  # levels, each node after its dependencies
        if kind == "b":
            b = plan.blocks[key]
            block_level[key] = max([block_level[j] for j in b.reads] + [level.get(t, 0) for t in b.provided],
                                   default=0)
        else:
            level[key] = max([sym_level(t) for t in free_symbols(value[key])], default=0)
    # stable by level: dependencies keep their order, and solve k goes after every level below k
    ranked = sorted(order, key=lambda n: block_level[n[1]] if n[0] == "b" else level[n[1]])

    def lev(e):
        return max([sym_level(t) for t in free_symbols(sp.sympify(e))], default=0)

    sequence, assignments = [], []
    pending = split_solves(spec, red[nout:], lev)
    for node in [*ranked, None]:  # None: the solves nothing after them needs
        rank = None if node is None else block_level[node[1]] if node[0] == "b" else level[node[1]]
        while pending and (rank is None or pending[0][0] <= rank):  # solve k before the first step needing it
            _, unknowns, n, m, mat, rhs = pending.pop(0)
            sequence.append(("solve", LoweredSolve(len(assignments), unknowns, n, m, mat, rhs)))
        if node is None:
            break
        if node[0] == "b":
            sequence.append(("call", node[1]))
        else:
            assignments.append((node[1], value[node[1]]))
            sequence.append(("let", assignments[-1]))
    solves = tuple(step for kind, step in sequence if kind == "solve")
    # ops: its own; inline() adds those of the blocks it calls (the manifest's count)
    ops = sum(sp.count_ops(e) for e in [*[e for _, e in assignments], *red]) + sum(solve_ops(s.n, s.k) for s in solves)
    low = Lowered(spec, tuple(assignments), tuple(red[: len(spec.out)]), tuple(red[len(spec.out):nout]), int(ops),
                  solves)
    return Blocked(low, tuple(sequence))


def inline(blocked: Blocked, plan: Plan) -> Lowered:
    """The function as one straight-line program: each block's assignments where the function calls it, the CSE
    temporaries renumbered in order (a block's and the function's own were numbered apart). The C's statements
    in the C's order, for the backends without blocks (casadi, the parameter bounds) and the op count."""
    low = blocked.lowered
    fresh = sp.numbered_symbols(TEMP_PREFIX)
    own: dict = {}
    program = {s for s, _ in low.spec.program}
    assignments, solves = [], []
    for kind, item in blocked.steps():
        if kind == "call":
            b = plan.blocks[item]
            local = {s: next(fresh) for s, _ in b.assignments if s not in b.defines}
            assignments += [(local.get(s, s), e.xreplace(local)) for s, e in b.assignments]
        elif kind == "let":
            sym, e = item
            e = e.xreplace(own)
            if sym not in program:
                own[sym] = next(fresh)
            assignments.append((own.get(sym, sym), e))
        else:
            solves.append(LoweredSolve(len(assignments), item.unknowns, item.n, item.k,
                                       tuple(e.xreplace(own) for e in item.matrix),
                                       tuple(e.xreplace(own) for e in item.rhs)))
    ops = low.ops + sum(plan.blocks[b].ops for b in blocked.calls)
    return Lowered(low.spec, tuple(assignments), tuple(e.xreplace(own) for e in low.outputs),
                   tuple(e.xreplace(own) for e in low.checks), ops, tuple(solves))


@dataclass(frozen=True)
class Lowering:
    """A model's functions after CSE: each one whole (lowered, in order) and, for an arm with shared blocks, the
    plan and each expression function against it (blocked, by name; what the C is written from)."""

    lowered: list[Lowered]
    plan: Plan | None
    blocked: dict[str, Blocked]


def lower_all(specs: list[FunctionSpec], params: set[str]) -> Lowering:
    """CSE of every function of a model: against its shared blocks where it has some (then each whole function is
    inline()'s of its blocked form: no second CSE of the whole program), else one CSE per function (lower)."""
    plan = plan_blocks(specs, params)
    blocked = {s.name: lower_blocked(s, plan) for s in specs if plan and s.template is None}
    return Lowering([inline(blocked[s.name], plan) if s.name in blocked else lower(s) for s in specs], plan, blocked)
