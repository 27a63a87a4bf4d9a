"""Where the time of one jitted call goes, by pipeline stage.

A ``jax.profiler`` trace of one call of a compiled program (the training ``update``, from
``python -m rspt_jax.evaluate.bench --stages train --profile DIR``), its device kernels summed
by name and mapped to the loop's stages through the optimised HLO: every kernel names the HLO
instruction it runs (``hlo_op``), and that instruction's ``op_name`` metadata carries the
``jax.named_scope`` path of the code that made it (``rspt_jax/control/loop.py`` and the sensing
step it calls, ``rspt_jax/sensing.py``, open one scope per stage, :data:`STAGES`). Kernels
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

#: the named scopes of the training loop, in pipeline order (rspt_jax/control/loop.py, rspt_jax/sensing.py)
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
