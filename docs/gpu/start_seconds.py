"""Start-up seconds of train.py runs launched by docs/gpu/train_queue.sh, from what a call brings
back: the call's output (`train_queue: NAME under N s (HH:MM:SS)` is when each run's process
started) and each run's metrics.csv (`wall_time` of every progress line, Unix seconds).

    python docs/gpu/start_seconds.py --card H200 --out docs/bench/X.json \\
        CALL_TXT:RUN_DIR[:LABEL] [CALL_TXT:RUN_DIR[:LABEL] ...]

Per run: `to_first_line_s` (process start to its first progress line: imports, env and network
set-up, the update's compile or its load from the compilation cache, and the first `log_every`
updates), `updates_in_first_line_s` (those updates at the run's median speed, to subtract),
`start_up_s` (the difference), `updates_s` (first to last progress line) and `total_s`. The
start time has one-second resolution (the call's clock), so each figure is good to about 1 s.
"""

import argparse
import csv
import datetime
import json
import re
import statistics


def run_row(call_txt: str, run_dir: str, label: str) -> dict:
    text = open(call_txt).read()
    name = run_dir.rstrip("/").split("/")[-1]
    launch = re.search(rf"train_queue: {re.escape(name)} under \d+ s \((\d\d:\d\d:\d\d)\)", text)
    if launch is None:
        raise SystemExit(f"{call_txt}: no 'train_queue: {name} under ...' line")
    rows = list(csv.DictReader(open(f"{run_dir}/metrics.csv")))
    if len(rows) < 2:
        raise SystemExit(f"{run_dir}/metrics.csv: fewer than two progress lines")
    first_line = datetime.datetime.fromtimestamp(float(rows[0]["wall_time"]), datetime.timezone.utc)
    # the launch's day: the call's `card: ...; DATE` line where it has one, else the first progress
    # line's (the launch precedes it by the start-up, minutes at most)
    day = re.search(r"card: .*; (\d{4}-\d\d-\d\d)T(\d\d:\d\d:\d\d)", text)
    day = (day[1], day[2]) if day else (first_line.date().isoformat(), launch[1])
    start = datetime.datetime.fromisoformat(f"{day[0]}T{launch[1]}+00:00")
    if launch[1] < day[1] or start > first_line:  # launched on the day before (HH:MM:SS sort as text)
        start += datetime.timedelta(days=1 if launch[1] < day[1] else -1)
    launch_day, start = start.date().isoformat(), start.timestamp()
    sps = statistics.median(float(r["env_steps_per_s"]) for r in rows[1:])
    first, last = float(rows[0]["wall_time"]), float(rows[-1]["wall_time"])
    in_first = float(rows[0]["env_steps"]) / sps
    return dict(run=run_dir, label=label, call=call_txt, date=launch_day, launched_utc=launch[1],
                first_line_env_steps=int(float(rows[0]["env_steps"])), median_sps=round(sps),
                to_first_line_s=round(first - start, 1), updates_in_first_line_s=round(in_first, 1),
                start_up_s=round(first - start - in_first, 1), updates_s=round(last - first, 1),
                total_s=round(last - start, 1), env_steps=int(float(rows[-1]["env_steps"])))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", metavar="CALL_TXT:RUN_DIR[:LABEL]")
    ap.add_argument("--card", required=True)
    ap.add_argument("--out", required=True)
    ns = ap.parse_args()
    rows = []
    for spec in ns.runs:
        parts = spec.split(":")
        if len(parts) not in (2, 3):
            raise SystemExit(f"'{spec}': give CALL_TXT:RUN_DIR or CALL_TXT:RUN_DIR:LABEL")
        rows.append(run_row(parts[0], parts[1], parts[2] if len(parts) == 3 else ""))
    out = dict(card=ns.card, command="python docs/gpu/start_seconds.py --card " + ns.card + " --out "
               + ns.out + " " + " ".join(ns.runs), rows=rows)
    with open(ns.out, "w") as f:
        json.dump(out, f, indent=1)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
