"""The summary of a robustness evaluation (:mod:`mjrace.eval.robustness`): rows, verdicts,
totals, the CSV file and the printed tables.

One *row* per track, entry (an agent alone or a pair) and car of the entry, over that entry's
races on the track (one race alone; ``pair_races`` for a pair):

| key | meaning |
|---|---|
| ``track``, ``track_class`` | the track's name and class (``ccw-steep``, ``oval``, ``file-cw`` ...) |
| ``mode``, ``entry``, ``car``, ``agent`` | ``alone`` or ``pair``; ``lqr`` or ``mcts-lqr vs lqr``; the car's index in the entry and its agent |
| ``races`` | races on record |
| ``finished`` | every race ended with ``race_finished`` |
| ``laps_completed``, ``laps_driven`` | completed laps over the races; laps driven counts a lap not completed as well |
| ``wall_contacts``, ``max_wall_per_lap``, ``wall_per_lap`` | wall contacts: total, most in any one lap, total per lap driven |
| ``wall_after_other_finished`` | wall contacts after the other car had finished (it then brakes to a stop and rolls on the track); empty alone |
| ``rear_end_contacts``, ``max_rear_ends_per_race``, ``rear_ends_first_lap`` | contacts in which this car hit the other from behind: total, most in one race, in the first lap of each race |
| ``best_lap_s``, ``raceline_lap_s``, ``lap_ratio`` | best lap, the racing line's lap-time estimate, their ratio |
| ``end_reasons`` | the races' end reasons for this car (``/``-separated, distinct) |
| ``passed``, ``failed`` | the row's verdict against its target (``None``: no target) and what failed |
| ``replay`` | the ``mjrace race`` command of the row's worst race (not finished first, then most contacts), to look at it with ``--plot`` |
"""

from __future__ import annotations

import csv
import os
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

#: Columns of ``summary.csv`` (every row's keys, in this order).
ROW_KEYS = (
    "track", "track_class", "mode", "entry", "car", "agent", "races", "finished",
    "laps_completed", "laps_driven", "wall_contacts", "max_wall_per_lap", "wall_per_lap",
    "wall_after_other_finished", "rear_end_contacts", "max_rear_ends_per_race",
    "rear_ends_first_lap", "best_lap_s", "raceline_lap_s", "lap_ratio",
    "end_reasons", "passed", "failed", "replay",
)
FINISHED = "race_finished"


def _check(row: dict[str, Any], target) -> list[str]:
    """What ``row`` misses of ``target`` (a :class:`~mjrace.eval.robustness.Target`)."""
    failed = []
    if target.finish and not row["finished"]:
        failed.append(f"not finished ({row['end_reasons']})")
    if target.max_wall_per_lap is not None and row["max_wall_per_lap"] > target.max_wall_per_lap:
        failed.append(f"{row['max_wall_per_lap']} wall contacts in a lap")
    if (target.max_rear_ends_per_race is not None
            and row["max_rear_ends_per_race"] > target.max_rear_ends_per_race):
        failed.append(f"{row['max_rear_ends_per_race']} rear-end contacts in a race")
    if target.max_lap_ratio is not None and (row["lap_ratio"] is None
                                             or row["lap_ratio"] > target.max_lap_ratio):
        failed.append("no lap" if row["lap_ratio"] is None else f"best lap {row['lap_ratio']:.3f}x")
    return failed


def replay_command(rec: dict[str, Any], scale: float = 1.0) -> str:
    """The ``mjrace race`` command that runs the race ``rec`` again (with the default time
    limit)."""
    parts = ["mjrace race", "--track", rec.get("track_arg", rec["track"])]
    if scale != 1.0:
        parts += ["--scale", f"{scale:g}"]
    parts += ["--car", rec.get("car", "h2h"), "--agents", ",".join(rec["agents"]),
              "--laps", str(rec["laps"]), "--seed", str(rec["seed"])]
    if rec.get("start_side"):
        parts += ["--start-side", rec["start_side"]]
    return " ".join(parts)


def _worst(recs: list[dict], car: int) -> dict:
    def badness(r: dict) -> tuple:
        if "error" in r:
            return (2, 0)
        c = r["cars"][car]
        return (int(c["end_reason"] != FINISHED),
                c["wall_collisions"] + c["opponent_collisions_from_behind"])
    return max(recs, key=badness)


def _row(track, mode: str, agents: list[str], car: int, recs: list[dict], target) -> dict[str, Any]:
    cars = [r["cars"][car] for r in recs if "error" not in r]
    errors = [r["error"] for r in recs if "error" in r]
    reasons = sorted({c["end_reason"] for c in cars} | ({"error"} if errors else set()))
    driven = [c["laps_completed"] + (0 if c["end_reason"] == FINISHED else 1) for c in cars]
    per_lap = [n for c in cars for n in c.get("wall_contacts_per_lap", [c["wall_collisions"]])]
    bests = [c["best_lap_s"] for c in cars if c["best_lap_s"] is not None]
    raceline = next((r["raceline_lap_time_s"] for r in recs if "error" not in r), None)
    best = min(bests) if bests else None
    wall = sum(c["wall_collisions"] for c in cars)
    rear = [c["opponent_collisions_from_behind"] for c in cars]
    after = [c.get("wall_contacts_after_other_finished") for c in cars]
    row: dict[str, Any] = {
        "track": track.name, "track_class": track.track_class, "mode": mode,
        "entry": " vs ".join(agents), "car": car, "agent": agents[car], "races": len(recs),
        "finished": bool(recs) and not errors and all(c["end_reason"] == FINISHED for c in cars),
        "laps_completed": sum(c["laps_completed"] for c in cars), "laps_driven": sum(driven),
        "wall_contacts": wall, "max_wall_per_lap": max(per_lap, default=0),
        "wall_per_lap": wall / sum(driven) if sum(driven) else None,
        "wall_after_other_finished": None if mode == "alone" else sum(a or 0 for a in after),
        "rear_end_contacts": sum(rear), "max_rear_ends_per_race": max(rear, default=0),
        "rear_ends_first_lap": sum(c.get("rear_ends_per_lap", [0])[0] for c in cars),
        "best_lap_s": best, "raceline_lap_s": raceline,
        "lap_ratio": best / raceline if best is not None and raceline else None,
        "end_reasons": "/".join(reasons), "passed": None, "failed": "",
        "replay": replay_command(_worst(recs, car), track.scale),
    }
    if errors:
        row["error"] = errors[0]
    if target is not None:
        failed = _check(row, target) + [f"error: {e}" for e in errors[:1]]
        row["passed"] = not failed
        row["failed"] = "; ".join(failed)
    return row


def _totals(rows: list[dict], verdicts: dict[str, dict[str, bool | None]]) -> list[dict[str, Any]]:
    """Per entry and car: tracks, finished, contacts, lap ratios, passes, end reasons."""
    groups: dict[tuple[str, int], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["entry"], r["car"]), []).append(r)
    out = []
    for (entry, car), rs in groups.items():
        ratios = [r["lap_ratio"] for r in rs if r["lap_ratio"] is not None]
        v = [x for x in verdicts[entry].values() if x is not None]
        reasons = Counter(x for r in rs for x in r["end_reasons"].split("/") if x and x != FINISHED)
        laps = sum(r["laps_driven"] for r in rs)
        out.append({
            "entry": entry, "car": car, "agent": rs[0]["agent"], "tracks": len(rs),
            "finished": sum(r["finished"] for r in rs),
            "tracks_with_wall_contact": sum(r["wall_contacts"] > 0 for r in rs),
            "wall_contacts": sum(r["wall_contacts"] for r in rs),
            "wall_per_lap": sum(r["wall_contacts"] for r in rs) / laps if laps else None,
            "wall_after_other_finished": (None if rs[0]["mode"] == "alone"
                                          else sum(r["wall_after_other_finished"] for r in rs)),
            "rear_end_contacts": sum(r["rear_end_contacts"] for r in rs),
            "rear_ends_first_lap": sum(r["rear_ends_first_lap"] for r in rs),
            "median_lap_ratio": float(np.median(ratios)) if ratios else None,
            "max_lap_ratio": max(ratios) if ratios else None,
            "rows_passed": sum(r["passed"] is True for r in rs),
            "entry_passed": sum(v) if v else None, "entry_judged": len(v),
            "other_end_reasons": dict(sorted(reasons.items())),
        })
    return out


def summarize(records: list[dict], cfg, tracks) -> dict[str, Any]:
    """The summary of the races ``records`` of the evaluation ``cfg`` on ``tracks``: ``rows``
    (see the module docstring), ``verdicts`` (per entry and track: every car passed; ``None``
    without targets), ``totals`` (per entry and car) and counts."""
    by_key: dict[tuple[str, str, tuple[str, ...]], list[dict]] = {}
    for rec in records:
        by_key.setdefault((rec["track"], rec["mode"], tuple(rec["agents"])), []).append(rec)
    entries = [("alone", (a,)) for a in cfg.agents] + [("pair", tuple(p)) for p in cfg.pairs]
    rows: list[dict[str, Any]] = []
    verdicts: dict[str, dict[str, bool | None]] = {" vs ".join(a): {} for _, a in entries}
    missing = 0
    for t in tracks:
        for mode, agents in entries:
            recs = sorted(by_key.get((t.name, mode, agents), []), key=lambda r: r["race"])
            want = 1 if mode == "alone" else cfg.pair_races
            missing += max(want - len(recs), 0)
            if not recs:
                continue
            new = []
            for car in range(len(agents)):
                target = cfg.alone_targets.get(agents[0]) if mode == "alone" else cfg.pair_target
                new.append(_row(t, mode, list(agents), car, recs, target))
            rows += new
            judged = [r["passed"] for r in new if r["passed"] is not None]
            verdicts[" vs ".join(agents)][t.name] = all(judged) if judged else None
    return {
        "track_set": cfg.tracks, "car": cfg.car, "agents": list(cfg.agents),
        "pairs": [list(p) for p in cfg.pairs], "laps": cfg.laps, "pair_laps": cfg.pair_laps,
        "pair_races": cfg.pair_races, "n_tracks": len(tracks), "n_races": len(records),
        "n_races_missing": missing, "rows": rows, "verdicts": verdicts,
        "totals": _totals(rows, verdicts),
    }


def write_csv(path: str | os.PathLike, rows: list[dict[str, Any]]) -> None:
    """``rows`` as CSV (columns :data:`ROW_KEYS`; empty cells for ``None``), written atomically."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(ROW_KEYS), extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else
                            f"{r[k]:.4f}" if isinstance(r[k], float) else r[k]) for k in ROW_KEYS})
    os.replace(tmp, p)


def _verdict(v: bool | None) -> str:
    return "" if v is None else ("ok " if v else "FAIL ")


def _cell(rows: list[dict], verdict: bool | None) -> str:
    """``ok w0 1.02x`` alone; ``FAIL w3/0 r1/2 DNF`` for a pair (per car: wall, rear-end)."""
    if not rows:
        return "-"
    dnf = [r["end_reasons"].replace(FINISHED, "").strip("/") for r in rows if not r["finished"]]
    tail = (" DNF:" + "/".join(d or "?" for d in dnf)) if dnf else ""
    if len(rows) == 1:
        r = rows[0]
        ratio = "-" if r["lap_ratio"] is None else f"{r['lap_ratio']:.2f}x"
        return f"{_verdict(verdict)}w{r['wall_contacts']} {ratio}{tail}"
    walls = "/".join(str(r["wall_contacts"]) for r in rows)
    rears = "/".join(str(r["rear_end_contacts"]) for r in rows)
    return f"{_verdict(verdict)}w{walls} r{rears}{tail}"


def _table(header: list[str], body: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + [
        "| " + " | ".join(r) + " |" for r in body]


def format_report(summary: dict[str, Any]) -> str:
    """Markdown: one row per track (a cell per entry: verdict, wall contacts, best lap over the
    racing line, or per car wall / rear-end contacts of a pair), then the totals per entry."""
    entries = list(summary["verdicts"])
    rows_of: dict[tuple[str, str], list[dict]] = {}
    order: dict[str, str] = {}
    for r in summary["rows"]:
        rows_of.setdefault((r["track"], r["entry"]), []).append(r)
        order.setdefault(r["track"], r["track_class"])
    body = [[t, cls] + [_cell(rows_of.get((t, e), []), summary["verdicts"][e].get(t)) for e in entries]
            for t, cls in order.items()]
    what = ([f"{summary['laps']} laps alone"] if summary["agents"] else []) + (
        [f"{summary['pair_races']} x {summary['pair_laps']} laps per pair"] if summary["pairs"] else [])
    lines = [f"Track set `{summary['track_set']}`, car `{summary['car']}`: {summary['n_tracks']} tracks, "
             f"{', '.join(what)}; {summary['n_races']} races"
             + (f", {summary['n_races_missing']} not run yet" if summary["n_races_missing"] else "")
             + ".", "",
             "Per track: `w` wall contacts (per car for a pair), `r` rear-end contacts (per car, "
             "the races of the pair summed), best lap over the racing line's estimate, `DNF:` "
             "end reasons of a race not finished; `ok`/`FAIL` against the targets.", ""]
    lines += _table(["track", "class"] + entries, body)

    def f(v, fmt):
        return "-" if v is None else fmt.format(v)

    tot = []
    for t in summary["totals"]:
        judged = t["entry_judged"]
        passed = "-" if t["entry_passed"] is None else f"{t['entry_passed']}/{judged}"
        reasons = ", ".join(f"{k} {n}" for k, n in t["other_end_reasons"].items()) or "-"
        tot.append([t["entry"], t["agent"], str(t["tracks"]), passed, str(t["finished"]),
                    f"{t['wall_contacts']} ({t['tracks_with_wall_contact']})",
                    f(t["wall_per_lap"], "{:.2f}"), f(t["wall_after_other_finished"], "{}"),
                    f"{t['rear_end_contacts']} ({t['rear_ends_first_lap']})",
                    f(t["median_lap_ratio"], "{:.3f}"), f(t["max_lap_ratio"], "{:.3f}"), reasons])
    lines += ["", "Totals per entry and car:", ""]
    lines += _table(["entry", "car", "tracks", "passed", "finished", "wall contacts (tracks)",
                     "wall / lap", "wall after other finished", "rear-end (lap 1)", "median lap ratio", "max lap ratio",
                     "not finished: reasons"], tot)
    return "\n".join(lines) + "\n"
