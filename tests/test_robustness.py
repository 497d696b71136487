"""The robustness evaluation: track sets, verdicts against the targets, the CLI run, resume."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest

from mjrace.cli import main
from mjrace.errors import ConfigError
from mjrace.eval.robustness import RobustnessConfig, Target, _per_lap, schedule
from mjrace.eval.robustness_report import ROW_KEYS, format_report, summarize
from mjrace.tracks.io import write_tum
from mjrace.tracks.registry import get_track, load_track, track_names
from mjrace.tracks.sets import GENERATED_CLASSES, track_set

# ----------------------------------------------------------------------------- track sets


def test_shipped_set_is_the_held_out_and_basic_registry_tracks():
    names = [t.name for t in track_set("shipped")]
    assert names[: len(track_names("test"))] == track_names("test")
    assert set(track_names("test") + track_names("val") + ["oval"]) <= set(names)
    assert not any(n.startswith("paper16") for n in names)
    classes = {t.name: t.track_class for t in track_set("shipped")}
    assert classes["test-0"] == "ccw-steep" and classes["oval"] == "oval"


def test_generated_set_cycles_the_four_classes_over_consecutive_seeds():
    ts = track_set("generated:5:seed=3000")
    assert [t.seed for t in ts] == [3000, 3001, 3002, 3003, 3004]
    assert {t.track_class for t in ts[:4]} == {f"{d}-{c}" for d, c in GENERATED_CLASSES}
    assert ts[4].track_class == ts[0].track_class
    assert all(t.source == "generated" and t.name == f"gen-{t.track_class}-{t.seed}" for t in ts)
    # Deterministic, and a seed gives the same track in every set that holds it.
    again = track_set("generated:2:seed=3000")
    assert [t.digest for t in again] == [t.digest for t in ts[:2]]
    assert track_set("generated:1", generated_seed=3001)[0] == ts[1]


def test_generated_track_written_as_tum_is_the_same_track(tmp_path):
    entry = track_set("generated:1:seed=3002")[0]
    path = entry.race_arg(tmp_path)
    assert Path(path).name == f"{entry.name}.csv"
    track = load_track(path)
    assert track.length == pytest.approx(entry.load().length, rel=1e-6)
    assert track_set(path)[0].digest == entry.digest


def test_folder_set_skips_raceline_files_and_scales(tmp_path):
    write_tum(get_track("oval"), tmp_path / "B.csv")
    write_tum(get_track("test-0"), tmp_path / "A.csv")
    (tmp_path / "A_raceline.csv").write_text("# x_m,y_m\n0,0\n1,0\n")
    ts = track_set(f"dir:{tmp_path}", scale=2.0)
    assert [t.name for t in ts] == ["A", "B"]
    assert all(t.source == "file" and t.scale == 2.0 for t in ts)
    assert ts[0].track_class == "file-ccw"
    assert ts[1].load().length == pytest.approx(2 * get_track("oval").length, rel=1e-3)


def test_list_of_names_groups_and_files_dedupes(tmp_path):
    write_tum(get_track("oval"), tmp_path / "my.csv")
    ts = track_set(f"test-0,oval,test,{tmp_path / 'my.csv'}")
    assert [t.name for t in ts] == ["test-0", "oval", "test-1", "test-2", "my"]


@pytest.mark.parametrize("spec, phrase", [
    ("", "empty item"),
    ("test-0,,oval", "empty item"),
    ("no-such-track", "unknown item 'no-such-track'"),
    ("generated:x", "not an integer"),
    ("generated:0", "must be >= 1"),
    ("generated", "is not generated:N"),
    ("generated:5:seeds=3000", "unknown option"),
    ("generated:5:seed=abc", "not an integer"),
    ("generated:50:seed=0", "overlap the training seeds"),
    ("generated:5:seed=600", "overlap the validation seeds"),
    ("generated:3:seed=1001", "include the seeds of registry tracks test-1, test-2"),
    ("dir:/no/such/folder", "is not a folder"),
])
def test_bad_track_set_is_a_config_error_naming_the_spec(spec, phrase):
    with pytest.raises(ConfigError) as exc:
        track_set(spec)
    assert f"track set {spec!r}" in str(exc.value) and phrase in str(exc.value)


def test_bad_files_in_a_set_are_refused_before_racing(tmp_path):
    with pytest.raises(ConfigError, match="no TUM CSV files"):
        track_set(f"dir:{tmp_path}")
    (tmp_path / "bad.csv").write_text("# x_m,y_m,w_tr_right_m,w_tr_left_m\n0,0,3,3\n1,0,x,3\n")
    with pytest.raises(ConfigError, match="not a number"):
        track_set(f"dir:{tmp_path}")
    write_tum(get_track("oval"), tmp_path / "sub" / "oval.csv")
    with pytest.raises(ConfigError, match="two different tracks are named 'oval'"):
        track_set(f"oval,{tmp_path / 'sub' / 'oval.csv'}", scale=2.0)


def test_generated_seed_just_above_the_test_tracks_is_accepted():
    assert track_set("generated:1:seed=1003")[0].seed == 1003


# ----------------------------------------------------------------------------- verdicts


def _car(agent, end="race_finished", laps=2, per_lap=(0, 0), rear=0, best=10.0):
    return {"agent": agent, "end_reason": end, "laps_completed": laps, "best_lap_s": best,
            "wall_collisions": sum(per_lap), "wall_contacts_per_lap": list(per_lap),
            "opponent_collisions_from_behind": rear}


def _rec(track, mode, agents, cars, race=0, raceline=10.0):
    return {"id": f"{track}|{mode}|{'|'.join(agents)}|{race}", "track": track, "mode": mode,
            "agents": list(agents), "race": race, "raceline_lap_time_s": raceline, "cars": cars,
            "laps": 2, "seed": race, "start_side": "right" if race % 2 else "left" if mode == "pair" else None}


def test_verdicts_follow_the_targets_of_the_config():
    cfg = RobustnessConfig(tracks="oval")
    tracks = track_set("oval")
    recs = [
        _rec("oval", "alone", ["lqr"], [_car("lqr", best=10.4)]),                       # ok
        _rec("oval", "alone", ["mcts-lqr"], [_car("mcts-lqr", per_lap=(0, 1))]),        # a wall
        _rec("oval", "alone", ["pure-pursuit"], [_car("pure-pursuit", per_lap=(1, 1), best=14.0)]),
        _rec("oval", "pair", ["mcts-lqr", "lqr"], [_car("mcts-lqr", laps=3, per_lap=(1, 0, 1), rear=2),
                                                   _car("lqr", laps=3)], race=0),
        _rec("oval", "pair", ["mcts-lqr", "lqr"], [_car("mcts-lqr", laps=3),
                                                   _car("lqr", "stuck", laps=1, per_lap=(0, 2))], race=1),
    ]
    s = summarize(recs, cfg, tracks)
    v = {e: d["oval"] for e, d in s["verdicts"].items()}
    assert v == {"lqr": True, "mcts-lqr": False, "pure-pursuit": True, "mcts-lqr vs lqr": False}
    rows = {(r["entry"], r["car"]): r for r in s["rows"]}
    assert rows[("lqr", 0)]["lap_ratio"] == pytest.approx(1.04)
    assert "1 wall contacts in a lap" in rows[("mcts-lqr", 0)]["failed"]
    pair_a, pair_b = rows[("mcts-lqr vs lqr", 0)], rows[("mcts-lqr vs lqr", 1)]
    assert pair_a["passed"] and pair_a["races"] == 2 and pair_a["max_rear_ends_per_race"] == 2
    assert pair_a["wall_contacts"] == 2 and pair_a["wall_per_lap"] == pytest.approx(2 / 6)
    assert not pair_b["passed"] and not pair_b["finished"]
    assert pair_b["end_reasons"] == "race_finished/stuck" and pair_b["laps_driven"] == 3 + 2
    assert "not finished" in pair_b["failed"] and "2 wall contacts in a lap" in pair_b["failed"]
    assert set(ROW_KEYS) <= set(pair_b)
    # The replay command is the worst race of the row: for lqr the race it did not finish.
    assert pair_b["replay"] == ("mjrace race --track oval --car h2h --agents mcts-lqr,lqr --laps 2 "
                                "--seed 1 --start-side right")
    assert pair_a["replay"].endswith("--seed 0 --start-side left")
    # The same races judged by other targets: the verdicts are the config's, not literals.
    lax = RobustnessConfig(tracks="oval", alone_targets={"mcts-lqr": Target(max_wall_per_lap=1)},
                           pair_target=Target(finish=False, max_wall_per_lap=2))
    v2 = {e: d["oval"] for e, d in summarize(recs, lax, tracks)["verdicts"].items()}
    assert v2 == {"lqr": None, "mcts-lqr": True, "pure-pursuit": None, "mcts-lqr vs lqr": True}
    text = format_report(s)
    assert "| oval | oval | ok w0 1.04x | FAIL w1 1.00x | ok w2 1.40x | FAIL w2/2 r2/0 DNF:stuck |" in text


def test_an_error_race_fails_its_row_and_wall_contacts_are_counted_per_lap():
    cfg = RobustnessConfig(tracks="oval", agents=("lqr",), pairs=())
    s = summarize([{"id": "x", "track": "oval", "mode": "alone", "agents": ["lqr"], "race": 0,
                    "laps": 2, "seed": 0, "error": "RacelineError: no line"}], cfg, track_set("oval"))
    (row,) = s["rows"]
    assert row["passed"] is False and "RacelineError" in row["failed"] and row["end_reasons"] == "error"
    assert _per_lap([0.5, 9.0, 10.5, 25.0], [10.0, 11.0], 3) == [2, 1, 1]
    assert _per_lap([10.0], [10.0, 11.0], 2) == [1, 0]  # at the line: the lap that ends there


def test_contact_details_per_lap_and_after_the_other_car_finished():
    from mjrace.eval.robustness import add_contact_details
    from mjrace.eval.trace import TraceEvent

    result = {"cars": [
        {"total_time_s": 20.0, "end_reason": "race_finished", "laps_completed": 2, "lap_times_s": [11.0, 9.0]},
        {"total_time_s": None, "end_reason": "stuck", "laps_completed": 1, "lap_times_s": [12.0]},
    ]}
    ev = [TraceEvent("rear_end", 1.0, 1, 0, 0), TraceEvent("contact", 1.0, 0, 0, 0),
          TraceEvent("wall", 2.0, 1, 1.234, 5.678), TraceEvent("overtake", 3.0, 0, 0, 0, other=1),
          TraceEvent("wall", 15.0, 0, 0, 0), TraceEvent("wall", 19.0, 1, 0, 0),
          TraceEvent("wall", 21.0, 1, 0, 0), TraceEvent("wall", 22.0, 1, 0, 0)]
    a, b = add_contact_details(result, ev, max_events=2)["cars"]
    assert a["wall_contacts_per_lap"] == [0, 1] and a["rear_ends_per_lap"] == [0, 0]
    assert b["wall_contacts_per_lap"] == [1, 3] and b["rear_ends_per_lap"] == [1, 0]
    assert a["wall_contacts_after_other_finished"] == 0       # the other car never finished
    assert b["wall_contacts_after_other_finished"] == 2       # at 21 and 22 s, after 20 s
    assert b["events"] == [["rear_end", 1.0, 0, 0], ["wall", 2.0, 1.23, 5.68]]  # overtakes left out
    alone = add_contact_details({"cars": [result["cars"][0]]}, [], 5)["cars"][0]
    assert alone["wall_contacts_after_other_finished"] is None and alone["events"] == []


def test_schedule_races_alone_then_pairs_with_alternating_sides():
    cfg = RobustnessConfig(tracks="oval", agents=("lqr", "pure-pursuit"), pairs=(("mcts-lqr", "lqr"),),
                           pair_races=3, laps=2, pair_laps=1, seed=7)
    races = schedule(cfg, track_set("oval,test-0"))
    assert [r["id"] for r in races[:5]] == ["oval|alone|lqr", "oval|alone|pure-pursuit",
                                            "oval|pair|mcts-lqr|lqr|0", "oval|pair|mcts-lqr|lqr|1",
                                            "oval|pair|mcts-lqr|lqr|2"]
    assert [r["start_side"] for r in races[2:5]] == ["left", "right", "left"]
    assert [r["seed"] for r in races[:5]] == [7, 7, 7, 8, 9]
    assert [r["laps"] for r in races[:5]] == [2, 2, 1, 1, 1]
    assert len(races) == 10 and len({r["id"] for r in races}) == 10


def test_config_refuses_nonsense():
    with pytest.raises(ConfigError, match="laps must be >= 1"):
        RobustnessConfig(laps=0)
    with pytest.raises(ConfigError, match="both are empty"):
        RobustnessConfig(agents=(), pairs=())


# ----------------------------------------------------------------------------- the command

ARGS = ["robustness", "--tracks", "oval,generated:1:seed=3000", "--agents", "pure-pursuit,lqr",
        "--no-pairs", "--laps", "1", "--no-progress"]


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("robust") / "out"
    rc = main([*ARGS, "--out", str(out)])
    return rc, out


def test_cli_run_writes_races_summary_json_and_csv(run, capsys):
    rc, out = run
    assert rc == 0
    races = _lines(out / "races.jsonl")
    assert sorted(r["id"] for r in races) == sorted(
        f"{t}|alone|{a}" for t in ("oval", "gen-ccw-moderate-3000") for a in ("pure-pursuit", "lqr"))
    for r in races:
        (car,) = r["cars"]
        assert car["end_reason"] and len(car["wall_contacts_per_lap"]) >= 1
        assert sum(car["wall_contacts_per_lap"]) == car["wall_collisions"]
        assert car["wall_contacts_after_other_finished"] is None and sum(car["rear_ends_per_lap"]) == 0
    assert (out / "tracks" / "gen-ccw-moderate-3000.csv").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_races"] == 4 and summary["n_races_missing"] == 0 and len(summary["rows"]) == 4
    with (out / "summary.csv").open() as f:
        table = list(csv.DictReader(f))
    assert list(table[0]) == list(ROW_KEYS) and len(table) == 4
    by_id = {f"{r['track']}|alone|{r['agents'][0]}": r for r in races}
    for row, line in zip(summary["rows"], table):
        rec = by_id[f"{row['track']}|alone|{row['agent']}"]
        car = rec["cars"][0]
        assert row["finished"] == (car["end_reason"] == "race_finished") and line["finished"] == str(row["finished"])
        assert row["wall_contacts"] == car["wall_collisions"] == int(line["wall_contacts"])
        assert row["lap_ratio"] == pytest.approx(car["best_lap_s"] / rec["raceline_lap_time_s"])
        assert float(line["lap_ratio"]) == pytest.approx(row["lap_ratio"], abs=1e-4)
        assert row["passed"] == (row["failed"] == "")
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["race_settings"]["laps"] == 1 and "gen-ccw-moderate-3000" in cfg["track_digests"]
    # A row's replay command runs its race again, with the same result.
    row = next(r for r in summary["rows"] if r["track"] == "oval" and r["agent"] == "lqr")
    capsys.readouterr()
    assert main([*row["replay"].split()[1:], "--no-progress", "--json", str(out / "replay.json")]) == 0
    again = json.loads((out / "replay.json").read_text())["cars"][0]
    assert again["best_lap_s"] == row["best_lap_s"] and again["wall_collisions"] == row["wall_contacts"]


def test_cli_run_resumes_without_new_races_and_refuses_other_settings(run, capsys):
    rc, out = run
    assert rc == 0
    before = (out / "races.jsonl").read_text()
    capsys.readouterr()
    shutil.rmtree(out / "tracks")  # not committed with the results: a rerun writes them again
    assert main([*ARGS, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert (out / "races.jsonl").read_text() == before
    assert (out / "tracks" / "gen-ccw-moderate-3000.csv").exists()
    assert "| oval | oval |" in printed and "| gen-ccw-moderate-3000 | ccw-moderate |" in printed
    for change in (["--laps", "2"], ["--seed", "3"], ["--car", "formula"]):
        assert main([*ARGS, *change, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "other settings" in err and change[0].strip("-") in err
    # A track set naming a known track whose geometry changed is refused as well.
    write_tum(get_track("test-0"), out.parent / "oval.csv")
    args = [a if a != "oval,generated:1:seed=3000" else str(out.parent / "oval.csv") for a in ARGS]
    assert main([*args, "--out", str(out)]) == 2
    assert "other tracks named oval" in capsys.readouterr().err
    assert (out / "races.jsonl").read_text() == before


def test_a_smaller_track_set_in_the_same_folder_summarises_only_its_tracks(run, tmp_path):
    rc, done = run
    out = tmp_path / "copy"
    shutil.copytree(done, out)
    args = [a if a != "oval,generated:1:seed=3000" else "oval" for a in ARGS]
    assert main([*args, "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert {r["track"] for r in summary["rows"]} == {"oval"} and summary["n_races_on_disk_not_asked"] == 2


@pytest.mark.slow
def test_pairs_in_two_workers_give_the_records_of_one(tmp_path):
    from mjrace.eval.robustness import run_robustness

    cfg = RobustnessConfig(tracks="oval", agents=("pure-pursuit",), pairs=(("mcts-lqr", "lqr"),),
                           laps=1, pair_laps=1)
    a = run_robustness(cfg, tmp_path / "a", progress=False, workers=1)
    b = run_robustness(cfg, tmp_path / "b", progress=False, workers=2)
    assert a["rows"] == b["rows"] and len(a["rows"]) == 3
    recs = {r["id"]: r for r in _lines(tmp_path / "a" / "races.jsonl")}
    assert [c["start_side"] for c in recs["oval|pair|mcts-lqr|lqr|0"]["cars"]] == ["left", "right"]
    assert [c["start_side"] for c in recs["oval|pair|mcts-lqr|lqr|1"]["cars"]] == ["right", "left"]
    for rec in recs.values():
        for car in rec["cars"]:
            assert sum(car["wall_contacts_per_lap"]) == car["wall_collisions"]
            if rec["mode"] == "pair":
                assert sum(car["rear_ends_per_lap"]) == car["opponent_collisions_from_behind"]
                assert 0 <= car["wall_contacts_after_other_finished"] <= car["wall_collisions"]
