"""Where the time of one jitted call goes, by pipeline stage.

A ``jax.profiler`` trace of one call of a compiled program (the training ``update``, from
``python -m rspt_jax.bench.bench --stages train --profile DIR``), its device kernels summed
by name and mapped to the loop's stages through the optimised HLO: every kernel names the HLO
instruction it runs (``hlo_op``), and that instruction's ``op_name`` metadata carries the
``jax.named_scope`` path of the code that made it (``rspt_jax/rl/loop.py`` and the sensing
step it calls, ``rspt_jax/sensing/sensing.py``, open one scope per stage, :data:`STAGES`). Kernels
outside every scope (loop bookkeeping, copies between scan iterations) count as ``"other"``.

Outputs, per profiled call (``write_profile``): ``<tag>.json`` (the summary: per-stage totals,
the top kernels, the update's wall time), ``<tag>.md`` (the same as Markdown tables) and
``<tag>.hlo.txt.gz`` (the optimised HLO, to read the hot fusions). The raw trace stays under
``<dir>/trace_<tag>/`` (open it in Perfetto or TensorBoard).

:func:`loop_census` counts, without running anything, how often each device loop (``scan`` /
``while``) of a jaxpr runs its body per call, by stage: on a GPU each iteration of a loop that is
not inside a CUDA-graph command buffer is a host round trip (its predicate is copied to the host,
which then launches the body's kernels), so a program of many short loop bodies is launch-bound
(``docs/gpu/loops.py`` runs it on the training update).

:func:`hlo_traffic` reads a compiled program's optimised HLO and sums the bytes its
instructions move per call with every loop counted as often as it runs, by stage, and the
collectives of a sharded program. XLA's own ``cost_analysis()`` counts a loop body once, so
its totals understate a training update (rollout, epochs and solver loops) by an order of
magnitude (``docs/gpu/cost.py`` reports both).
"""

from __future__ import annotations

import glob
import gzip
import json
import os
import re
import time
from collections import defaultdict
from typing import Any, Callable

import jax
import jax.extend.core  # ClosedJaxpr, Jaxpr (loop_census)

#: the named scopes of the training loop, in pipeline order (rspt_jax/rl/loop.py, rspt_jax/sensing/sensing.py)
STAGES = ("physics", "reset", "render", "perception", "predict", "ground_truth", "policies",
          "gae", "ppo_tracker", "ppo_target", "predictor_update")
OTHER = "other"

_INSTR = re.compile(r'^\s*(?:ROOT\s+)?%?([\w.\-]+)\s*=\s.*?metadata=\{[^}]*?op_name="([^"]*)"')


def _norm(name: str) -> str:
    """Kernel and HLO spellings of one instruction name agree after this (``a.12`` = ``a_12``)."""
    return name.replace(".", "_").replace("-", "_")


def hlo_op_names(hlo_text: str) -> dict[str, str]:
    """Instruction name (normalised, :func:`_norm`) -> its ``op_name`` metadata, for every
    instruction of an HLO module's text that has one."""
    out = {}
    for line in hlo_text.splitlines():
        m = _INSTR.match(line)
        if m:
            out[_norm(m.group(1))] = m.group(2)
    return out


_WRAPPED = re.compile(r"^(?:[\w]+\()+([\w]+)\)+$")


def stage_of(op_name: str | None) -> str:
    """The outermost scope of :data:`STAGES` in an ``op_name`` path, else :data:`OTHER`.

    A scope opened inside a transformed function appears wrapped in the transformation's name
    (``vmap(render)``, ``transpose(jvp(perception))``); the wrapped name counts as the scope.
    """
    for part in (op_name or "").split("/"):
        m = _WRAPPED.match(part)
        name = m.group(1) if m else part
        if name in STAGES:
            return name
    return OTHER


def load_trace(trace_dir: str) -> list[dict]:
    """Events of the newest ``perfetto_trace.json.gz`` under ``trace_dir``."""
    paths = sorted(glob.glob(os.path.join(trace_dir, "**", "perfetto_trace.json.gz"), recursive=True),
                   key=os.path.getmtime)
    if not paths:
        raise FileNotFoundError(f"no perfetto_trace.json.gz under {trace_dir}")
    with gzip.open(paths[-1], "rt") as f:
        data = json.load(f)
    return data["traceEvents"] if isinstance(data, dict) else data


def device_ops(events: list[dict]) -> list[dict]:
    """The device's kernel events as ``{"name", "hlo_op", "dur_us", "thread"}``.

    On a GPU: the events of the ``/device:GPU:*`` processes' stream threads (the raw
    kernels; the derived "XLA Ops" / "XLA Modules" lines would count them twice). On the
    CPU, where XLA runs thunks on host threads: every event that names an ``hlo_op``.
    """
    procs, threads = {}, {}
    for e in events:
        if e.get("ph") == "M" and e.get("name") == "process_name":
            procs[e["pid"]] = e.get("args", {}).get("name", "")
        if e.get("ph") == "M" and e.get("name") == "thread_name":
            threads[(e["pid"], e.get("tid"))] = e.get("args", {}).get("name", "")
    dev = {pid for pid, n in procs.items() if n.startswith("/device:") and "CPU" not in n}
    streams = {k for k, n in threads.items() if k[0] in dev and n.lower().startswith("stream")}
    out = []
    for e in events:
        if e.get("ph") != "X" or "dur" not in e:
            continue
        args = e.get("args", {}) or {}
        key = (e.get("pid"), e.get("tid"))
        if dev:
            if e.get("pid") not in dev or (streams and key not in streams):
                continue
        elif "hlo_op" not in args:
            continue
        out.append({"name": e.get("name", ""), "hlo_op": args.get("hlo_op"), "dur_us": float(e["dur"]),
                    "thread": threads.get(key, "")})
    return out


def summarize(ops: list[dict], op_names: dict[str, str], top: int = 15) -> dict:
    """Per-stage totals and the ``top`` kernels (by summed time) of :func:`device_ops`."""
    total = sum(o["dur_us"] for o in ops) or 1.0
    by_kernel: dict[str, dict] = {}
    by_stage: dict[str, dict] = defaultdict(lambda: {"ms": 0.0, "kernels": 0})
    for o in ops:
        hlo = o["hlo_op"] or o["name"]
        op_name = op_names.get(_norm(hlo)) or op_names.get(_norm(o["name"]))
        stage = stage_of(op_name)
        k = by_kernel.setdefault(o["name"], {"kernel": o["name"], "us": 0.0, "calls": 0,
                                            "stages": defaultdict(float), "hlo_op": hlo, "op_name": op_name})
        k["us"] += o["dur_us"]
        k["calls"] += 1
        k["stages"][stage] += o["dur_us"]
        by_stage[stage]["ms"] += o["dur_us"] / 1e3
        by_stage[stage]["kernels"] += 1
    kernels = sorted(by_kernel.values(), key=lambda k: -k["us"])
    rows = []
    for k in kernels[:top]:
        main = max(k["stages"].items(), key=lambda kv: kv[1])[0]
        rows.append({"kernel": k["kernel"], "ms": round(k["us"] / 1e3, 3), "share": round(k["us"] / total, 4),
                     "calls": k["calls"], "stage": main if len(k["stages"]) == 1 else
                     f"{main} (+{len(k['stages']) - 1} more)", "hlo_op": k["hlo_op"],
                     "op_name": (k["op_name"] or "")[:160]})
    stages = {s: {"ms": round(v["ms"], 3), "share": round(v["ms"] * 1e3 / total, 4), "kernels": v["kernels"]}
              for s, v in sorted(by_stage.items(), key=lambda kv: -kv[1]["ms"])}
    return {"device_ms": round(total / 1e3, 3), "kernels": len(ops), "distinct_kernels": len(by_kernel),
            "stages": stages, "top": rows}


def markdown(summary: dict, title: str = "") -> str:
    """The summary as two Markdown tables (stages, then the top kernels)."""
    lines = [f"### {title}" if title else "", "",
             f"Device kernel time {summary['device_ms']:.1f} ms in {summary['kernels']:,} kernels "
             f"({summary['distinct_kernels']:,} distinct)"
             + (f"; wall time of the call {summary['wall_ms']:.1f} ms" if "wall_ms" in summary else "") + ".", "",
             "| stage | ms | share | kernels |", "| --- | ---: | ---: | ---: |"]
    for s, v in summary["stages"].items():
        lines.append(f"| {s} | {v['ms']:.1f} | {100 * v['share']:.1f} % | {v['kernels']:,} |")
    lines += ["", "| ms | share | calls | stage | kernel | op_name |", "| ---: | ---: | ---: | --- | --- | --- |"]
    for r in summary["top"]:
        op = (r["op_name"] or "").split("/")
        lines.append(f"| {r['ms']:.1f} | {100 * r['share']:.1f} % | {r['calls']:,} | {r['stage']} | "
                     f"`{r['kernel'][:48]}` | `{'/'.join(op[-3:])[:70]}` |")
    return "\n".join(lines) + "\n"


def profile_call(call: Callable[[], Any], hlo_text: str, out_dir: str, tag: str, top: int = 15) -> dict:
    """Traces one ``call()`` (already compiled and warmed up), writes ``out_dir/<tag>.{json,md,
    hlo.txt.gz}`` and returns the summary (with ``wall_ms``)."""
    os.makedirs(out_dir, exist_ok=True)
    trace_dir = os.path.join(out_dir, f"trace_{tag}")
    with jax.profiler.trace(trace_dir, create_perfetto_trace=True):
        t0 = time.perf_counter()
        jax.block_until_ready(call())
        wall = time.perf_counter() - t0
    summary = summarize(device_ops(load_trace(trace_dir)), hlo_op_names(hlo_text), top)
    summary["wall_ms"] = round(1e3 * wall, 3)
    summary["device"] = getattr(jax.devices()[0], "device_kind", str(jax.devices()[0]))
    with open(os.path.join(out_dir, f"{tag}.json"), "w") as f:
        json.dump(summary, f, indent=1)
    with open(os.path.join(out_dir, f"{tag}.md"), "w") as f:
        f.write(markdown(summary, tag))
    with gzip.open(os.path.join(out_dir, f"{tag}.hlo.txt.gz"), "wt") as f:
        f.write(hlo_text)
    return summary


def _scope_of(eqn) -> str:
    return str(getattr(eqn.source_info, "name_stack", "") or "")


def _sub_jaxprs(eqn) -> list:
    """Every sub-jaxpr (open) among an equation's parameters."""
    out = []
    for v in eqn.params.values():
        for x in v if isinstance(v, (tuple, list)) else (v,):
            if isinstance(x, jax.extend.core.ClosedJaxpr):
                out.append(x.jaxpr)
            elif isinstance(x, jax.extend.core.Jaxpr):
                out.append(x)
    return out


def loop_census(jaxpr, while_trips: int = 1, scope: str = "", mult: int = 1,
                rows: dict | None = None) -> dict[tuple[str, str, str], int]:
    """``{(stage, kind, detail): body runs per call}`` of every loop in ``jaxpr`` (a
    ``jax.extend.core.Jaxpr``; ``jax.make_jaxpr(f)(*args).jaxpr``).

    A ``scan`` of length L with ``unroll`` u runs ceil(L / u) iterations (fully unrolled: none,
    straight-line code, but its body's loops still run L times); a ``while`` runs an unknown
    number, counted as ``while_trips`` (e.g. MJX's solver loop: at most ``opt.iterations``).
    Counts multiply through nesting; of a ``cond``'s branches the one with most iterations
    counts. ``stage`` is :func:`stage_of` the scope path the loop sits in."""
    rows = defaultdict(int) if rows is None else rows
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        here = "/".join(s for s in (scope, _scope_of(eqn)) if s)
        if name == "scan":
            length, unroll = eqn.params["length"], eqn.params.get("unroll", 1)
            unroll = length if unroll is True else max(int(unroll), 1)
            if unroll < length:
                rows[(stage_of(here), "scan", f"length {length}")] += mult * -(-length // unroll)
            loop_census(eqn.params["jaxpr"].jaxpr, while_trips, here, mult * length, rows)
        elif name == "while":
            rows[(stage_of(here), "while", f"{while_trips} trips")] += mult * while_trips
            for sub in (eqn.params["cond_jaxpr"].jaxpr, eqn.params["body_jaxpr"].jaxpr):
                loop_census(sub, while_trips, here, mult * while_trips, rows)
        elif name == "cond":
            branches = [loop_census(b.jaxpr, while_trips, here, mult) for b in eqn.params["branches"]]
            for k, v in max(branches, key=lambda r: sum(r.values())).items():
                rows[k] += v
        else:
            for sub in _sub_jaxprs(eqn):
                loop_census(sub, while_trips, here, mult, rows)
    return dict(rows)


# ----------------------------------------------------------------------------- compiled HLO, loops counted
_COMP = re.compile(r"^(?:ENTRY\s+)?%([\w.\-]+)\s.*\{\s*$")
_OPLINE = re.compile(r"^\s*(?:ROOT\s+)?%([\w.\-]+)\s*=\s*(.*?)\s([a-z][\w\-]*)\((.*)$")
_BYTES = {"pred": 1, "s2": 0.25, "u2": 0.25, "s4": 0.5, "u4": 0.5, "s8": 1, "u8": 1, "s16": 2, "u16": 2, "f16": 2,
          "bf16": 2, "s32": 4, "u32": 4, "f32": 4, "s64": 8, "u64": 8, "f64": 8, "c64": 8, "c128": 16,
          "f8e4m3fn": 1, "f8e5m2": 1, "f8e4m3fnuz": 1, "f8e5m2fnuz": 1, "f8e4m3b11fnuz": 1, "f8e4m3": 1,
          "f8e3m4": 1, "f4e2m1fn": 0.5, "f8e8m0fnu": 1}
# an array type, e.g. f32[64,<=8]{1,0}: dtype, dims (a bounded dim counts at its bound)
_ARRAY = re.compile(r"\b(" + "|".join(sorted(_BYTES, key=len, reverse=True)) + r")\[([\d,<=]*)\]")
_TRIPS = re.compile(r'"known_trip_count":\{"n":"(\d+)"\}')
_OPNAME = re.compile(r'op_name="([^"]*)"')
#: instructions that move no data of their own
_FREE = {"parameter", "constant", "tuple", "get-tuple-element", "bitcast", "after-all", "partition-id", "replica-id",
         "opt-barrier", "add-dependency", "domain"}
COLLECTIVES = ("all-reduce", "all-gather", "reduce-scatter", "all-to-all", "collective-permute",
               "collective-broadcast")


def _type_bytes(text: str) -> float:
    """Bytes of every array in an HLO type (an array or a tuple of them)."""
    total = 0.0
    for dtype, dims in _ARRAY.findall(text):
        n = 1
        for d in dims.split(","):
            if d:
                n *= int(d.lstrip("<="))
        total += n * _BYTES[dtype]
    return total


def _hlo_computations(hlo_text: str) -> tuple[dict[str, list[str]], str]:
    comps, entry, cur = {}, None, None
    for line in hlo_text.splitlines():
        m = _COMP.match(line)
        if m and "=" not in line.split("{")[0].split("(")[0]:
            cur = m.group(1)
            comps[cur] = []
            if line.startswith("ENTRY"):
                entry = cur
        elif line.strip() == "}":
            cur = None
        elif cur is not None:
            comps[cur].append(line)
    return comps, entry


def _called(line: str, op: str) -> list[str]:
    """The computations a ``call`` (one) or ``conditional`` (its branches) runs."""
    if op == "conditional":
        m = re.search(r"branch_computations=\{([^}]*)\}", line)
        if m:
            return re.findall(r"%([\w.\-]+)", m.group(1))
        return re.findall(r"(?:true|false)_computation=%([\w.\-]+)", line)
    m = re.search(r"(?:to_apply|calls)=%([\w.\-]+)", line)
    return [m.group(1)] if m else []


#: ops XLA runs in place on their first operand (a fusion counts as one when its root is one)
_IN_PLACE = ("dynamic-update-slice", "scatter")


#: ops that read only part of their first operand (as much as their result)
_SLICING = ("gather", "dynamic-slice", "slice")


def _operands(rest: str) -> list[str]:
    """The operand names of an instruction, from the text after its op's ``(`` up to the
    matching ``)`` (operand types may hold parentheses and braces of their own)."""
    depth = 0
    for i, c in enumerate(rest):
        if c in "({[":
            depth += 1
        elif c in ")}]":
            if depth == 0 and c == ")":
                return re.findall(r"%([\w.\-]+)", rest[:i])
            depth -= 1
    return re.findall(r"%([\w.\-]+)", rest)


def _in_place(op: str, line: str, name: str, shapes: dict, roots: dict, params_of: dict):
    """``(buffer operand index, update bytes)`` of an instruction XLA runs in place (a
    dynamic-update-slice or scatter, or a fusion whose root is one and whose buffer is one of
    the fusion's parameters), else None."""
    update_at = {"dynamic-update-slice": 1, "scatter": 2}
    if op in update_at:
        ops = _operands(line.split(op + "(", 1)[1])
        return (0, shapes.get(ops[update_at[op]], 0.0)) if len(ops) > update_at[op] else None
    if op != "fusion":
        return None
    called = _fused(line)
    root = roots.get(called)
    if root is None or root[0] not in update_at or len(root[1]) <= update_at[root[0]]:
        return None
    buffer = params_of.get(called, {}).get(root[1][0])
    if buffer is None:  # the buffer is made inside the fusion (e.g. zeros): not in place
        return None
    return buffer, shapes.get(root[1][update_at[root[0]]], 0.0)


def _collective(op: str, result: str, line: str, roots: dict) -> tuple[str, float]:
    """``(kind, bytes it delivers)`` of a collective (kind "" for other ops): a ``*-start``
    counts its result (the last array of its tuple), an ``async-start`` the collective it wraps."""
    if op == "async-start":
        root = roots.get(_fused(line))
        return (root[0], root[2]) if root else ("", 0.0)
    if op.endswith("-start"):
        arrays = _ARRAY.findall(result)
        return op[:-len("-start")], (_type_bytes("{}[{}]".format(*arrays[-1])) if arrays else 0.0)
    return op, _type_bytes(result)


def _fused(line: str) -> str | None:
    m = re.search(r"calls=%([\w.\-]+)", line)
    return m.group(1) if m else None


class _Traffic:
    """What :func:`hlo_traffic` sums (per call of one computation)."""

    def __init__(self):
        self.bytes = 0.0
        self.by_stage = defaultdict(float)
        self.collectives = defaultdict(lambda: [0.0, 0.0])  # kind -> [calls, bytes]
        self.collectives_by_stage = defaultdict(float)
        self.unknown_loops: list[str] = []
        self.by_instruction = defaultdict(float)  # (name, op, stage) -> bytes

    def add(self, other: "_Traffic", times: float) -> None:
        self.bytes += times * other.bytes
        for k, v in other.by_stage.items():
            self.by_stage[k] += times * v
        for k, (c, b) in other.collectives.items():
            self.collectives[k][0] += times * c
            self.collectives[k][1] += times * b
        for k, v in other.collectives_by_stage.items():
            self.collectives_by_stage[k] += times * v
        self.unknown_loops += other.unknown_loops
        for k, v in other.by_instruction.items():
            self.by_instruction[k] += times * v


def hlo_traffic(hlo_text: str, unknown_trips: int = 1, top: int = 0) -> dict:
    """Bytes moved per call of a compiled program, with every loop counted as often as it runs.

    XLA's ``cost_analysis()`` counts a ``while`` body once, whatever its trip count (a scan of 100
    matmuls counts as one), so its totals compare only programs with the same loops. This walks
    the optimised HLO text (``compiled.as_text()``) from the entry computation: each data-moving
    top-level instruction (a fusion, a copy, a custom call, a collective ...) counts the bytes
    of its operands plus its result (as XLA counts a fusion), except that an operand only
    gathered or sliced (also inside a fusion) counts what is read of it, and an in-place update
    (a dynamic-update-slice or scatter) its update twice and not its buffer; times the product of the trip
    counts of the loops around it (XLA's ``known_trip_count``; a loop without one counts
    ``unknown_trips`` times and is listed); of a ``conditional``'s branches the largest counts.
    Collectives (:data:`COLLECTIVES`) are also counted by the bytes of their result.

    Returns ``{"bytes": per call, "by_stage": {stage: bytes}, "collectives": {kind: {"calls",
    "bytes"}}, "collectives_by_stage": {stage: bytes}, "unknown_loops": [loop bodies]}``, with
    ``top`` > 0 also ``"top"``: the ``top`` instructions that move most, as ``{"name", "op",
    "stage", "bytes", "op_name"}``; stages are :func:`stage_of` the instructions' ``op_name``.
    """
    comps, entry = _hlo_computations(hlo_text)
    shapes: dict[str, float] = {}
    for lines in comps.values():
        for line in lines:
            m = _OPLINE.match(line)
            if m:
                shapes[m.group(1)] = _type_bytes(m.group(2))
    roots = {}  # computation -> (op, operand names, result bytes) of its ROOT instruction
    params_of = {}  # computation -> {parameter name: index}
    reads = {}  # fused computation -> {parameter index: bytes read} of the parameters only sliced
    for cname, lines in comps.items():
        params, partial, whole = {}, defaultdict(float), set()
        alias = {}  # a bitcast of a parameter (the same bytes) -> the parameter
        params_of[cname] = params
        for line in lines:
            m = _OPLINE.match(line)
            if not m:
                continue
            if line.lstrip().startswith("ROOT"):
                roots[cname] = (m.group(3), _operands(m.group(4)), _type_bytes(m.group(2)))
                whole.update(alias.get(a, a) for a in roots[cname][1][:1] if m.group(3) == "bitcast")
            if m.group(3) == "parameter":
                params[m.group(1)] = int(re.match(r"(\d+)", m.group(4)).group(1))
                continue
            args = [alias.get(a, a) for a in _operands(m.group(4))]
            if m.group(3) == "bitcast" and args and args[0] in params:
                alias[m.group(1)] = args[0]
                continue
            for k, a in enumerate(args):
                if a in params:
                    if k == 0 and m.group(3) in _SLICING:
                        partial[a] += _type_bytes(m.group(2))
                    else:
                        whole.add(a)
        reads[cname] = {params[a]: b for a, b in partial.items() if a not in whole}
    memo: dict[str, _Traffic] = {}

    def walk(name: str) -> _Traffic:
        if name in memo:
            return memo[name]
        t = memo[name] = _Traffic()  # (a cycle, impossible in HLO, would count nothing)
        for line in comps.get(name, []):
            m = _OPLINE.match(line)
            if not m:
                continue
            result, op, rest = m.group(2), m.group(3), m.group(4)
            if op == "while":
                trips = _TRIPS.search(line)
                n = int(trips.group(1)) if trips else unknown_trips
                body = re.search(r"body=%([\w.\-]+)", line).group(1)
                if not trips:
                    t.unknown_loops.append(body)
                t.add(walk(body), n)
                t.add(walk(re.search(r"condition=%([\w.\-]+)", line).group(1)), n + 1)
                continue
            if op in ("call", "conditional"):
                subs = [walk(c) for c in _called(line, op)]
                if subs:
                    t.add(max(subs, key=lambda x: x.bytes), 1)
                continue
            if op in _FREE or op.endswith("-done"):
                continue
            sizes = [shapes.get(o, 0.0) for o in _operands(rest)]
            out_bytes = _type_bytes(result)
            if op in _SLICING and sizes:  # reads the slice, not the whole operand
                sizes[0] = min(sizes[0], out_bytes)
            elif op == "fusion":
                for i, b in reads.get(_fused(line), {}).items():
                    if i < len(sizes):
                        sizes[i] = min(sizes[i], b)
            place = _in_place(op, line, m.group(1), shapes, roots, params_of)
            if place is not None:
                # updated in place: the buffer is neither read nor written whole, the update is
                # written (and the other operands read)
                buffer, update = place
                moved = sum(b for i, b in enumerate(sizes) if i != buffer) + update
            else:
                moved = out_bytes + sum(sizes)
            opname = _OPNAME.search(line)
            stage = stage_of(opname.group(1) if opname else None)
            t.bytes += moved
            t.by_stage[stage] += moved
            if top:
                t.by_instruction[(m.group(1), op, stage)] += moved
            kind, moved_c = _collective(op, result, line, roots)
            if kind in COLLECTIVES:
                t.collectives[kind][0] += 1
                t.collectives[kind][1] += moved_c
                t.collectives_by_stage[stage] += moved_c
        return t

    if entry is None:
        raise ValueError("no ENTRY computation in the HLO text (pass compiled.as_text())")
    t = walk(entry)
    out = {"bytes": t.bytes, "by_stage": dict(t.by_stage),
           "collectives": {k: {"calls": c, "bytes": b} for k, (c, b) in t.collectives.items()},
           "collectives_by_stage": dict(t.collectives_by_stage), "unknown_loops": t.unknown_loops}
    if top:
        names = hlo_op_names(hlo_text)
        out["top"] = [{"name": n, "op": op, "stage": st, "bytes": b, "op_name": names.get(_norm(n))}
                      for (n, op, st), b in sorted(t.by_instruction.items(), key=lambda kv: -kv[1])[:top]]
    return out
