"""Races and tournaments: results, JSON, determinism, CLI errors, resumable tournaments."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from mjrace.cli import main
from mjrace.errors import ConfigError, MjraceError
from mjrace.eval import race_runner, tournament
from mjrace.eval.race_runner import (
    RESULT_KEYS,
    RaceSetup,
    VideoConfig,
    check_video_path,
    format_table,
    run_race,
    write_json_atomic,
)
from mjrace.eval.tournament import TournamentConfig, run_tournament, schedule, summarize

RACE = RaceSetup(track="test-0", agents=("mcts-lqr", "lqr"), laps=1, seed=1)
RACE_ARGS = ["race", "--track", "test-0", "--agents", "mcts-lqr,lqr", "--laps", "1", "--seed", "1",
             "--no-progress"]


def _tiny(seed: int = 0, **kw) -> RaceSetup:
    """A race stopped by its time limit after 0.1 s (start grid, no laps)."""
    return RaceSetup(track="oval", agents=("pure-pursuit", "pure-pursuit"), laps=1, seed=seed,
                     time_limit_factor=0.0, time_limit_extra_s=0.1, **kw)


@pytest.fixture(scope="module")
def result():
    return run_race(RACE, progress=False)


def test_race_result_has_documented_keys_finite_laps_and_winner(result):
    for key in ("track", "car", "laps", "seed", "winner", "winner_index", "cars",
                "raceline_lap_time_s"):
        assert key in result
    assert (result["track"], result["car"], result["laps"], result["seed"]) == ("test-0", "h2h", 1, 1)
    cars = result["cars"]
    assert [c["agent"] for c in cars] == list(RACE.agents)
    for c in cars:
        assert set(RESULT_KEYS) <= set(c)
        assert c["laps_completed"] == 1 and len(c["lap_times_s"]) == 1
        assert c["end_reason"] == "race_finished"
        for k in ("total_time_s", "best_lap_s", "mean_lap_s", "mean_raceline_distance_m"):
            assert math.isfinite(c[k]), (k, c[k])
        # One lap: the lap is the whole race; no car beats the racing line's own lap time by much.
        assert c["best_lap_s"] == pytest.approx(c["total_time_s"], abs=0.05)
        assert 0.9 * result["raceline_lap_time_s"] < c["best_lap_s"] < 3 * result["raceline_lap_time_s"]
        assert c["wall_collisions"] >= 0 and c["illegal_lane_changes"] >= 0
    assert sorted(c["position"] for c in cars) == [1, 2]
    assert sorted(c["start_side"] for c in cars) == ["left", "right"]
    first = min(cars, key=lambda c: c["position"])
    assert result["winner"] == first["agent"] == cars[result["winner_index"]]["agent"]
    assert first["total_time_s"] <= max(c["total_time_s"] for c in cars)


def test_format_table_lists_cars_in_finishing_order(result):
    text = format_table(result)
    lines = text.splitlines()
    assert lines[0].startswith("track test-0") and "laps 1" in lines[0] and "seed 1" in lines[0]
    assert lines[1].split()[:2] == ["pos", "agent"]
    assert set(lines[2]) <= {"-", " "}
    rows = [ln.split() for ln in lines[3:]]
    order = sorted(result["cars"], key=lambda c: c["position"])
    assert [r[1] for r in rows] == [c["agent"] for c in order]
    assert [r[0] for r in rows] == ["1", "2"]
    assert rows[0][2] == f"{order[0]['total_time_s']:.2f}"
    # Missing values (no lap finished) show as "-".
    blank = {**result, "cars": [{**c, "best_lap_s": None, "mean_lap_s": None,
                                 "total_time_s": None} for c in result["cars"]]}
    assert format_table(blank).splitlines()[3].split()[2:5] == ["-", "-", "-"]


def test_cli_race_writes_json_equal_to_the_same_seeded_race(result, tmp_path, capsys):
    out = tmp_path / "race.json"
    out.write_text("old")
    assert main([*RACE_ARGS, "--json", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert "mcts-lqr" in stdout and f"results: {out}" in stdout
    loaded = json.loads(out.read_text())
    # Same seed, same race: the CLI's result equals the fixture's, to the last digit.
    assert loaded == json.loads(json.dumps(result))
    assert [p.name for p in tmp_path.iterdir()] == ["race.json"]  # no temporary left


def test_seed_sets_start_sides_and_time_limit_ends_race():
    sides = {}
    for seed in range(4):
        r = run_race(_tiny(seed), progress=False)
        sides[seed] = tuple(c["start_side"] for c in r["cars"])
        assert r["winner"] is None and r["winner_index"] is None
        for c in r["cars"]:
            assert c["end_reason"] == "time_limit" and c["laps_completed"] == 0
            assert c["best_lap_s"] is None and c["lap_times_s"] == []
        assert sorted(c["position"] for c in r["cars"]) == [1, 2]
        json.loads(json.dumps(r, allow_nan=False))
    assert set(sides.values()) == {("left", "right"), ("right", "left")}


def test_write_json_atomic_replaces_or_keeps_the_old_file(tmp_path, monkeypatch):
    p = tmp_path / "r.json"
    write_json_atomic(p, {"a": [1, 2.5, None]})
    assert json.loads(p.read_text()) == {"a": [1, 2.5, None]}
    write_json_atomic(p, {"b": 1})
    assert json.loads(p.read_text()) == {"b": 1}
    assert sorted(x.name for x in tmp_path.iterdir()) == ["r.json"]
    # Data that cannot be written, or a crash before the rename, leaves the old file whole.
    with pytest.raises(TypeError):
        write_json_atomic(p, {"c": object()})
    assert json.loads(p.read_text()) == {"b": 1}

    def boom(src, dst):
        raise OSError("disk gone")

    monkeypatch.setattr(race_runner.os, "replace", boom)
    with pytest.raises(OSError):
        write_json_atomic(p, {"d": 2})
    assert json.loads(p.read_text()) == {"b": 1}


def test_check_video_path(tmp_path):
    assert check_video_path(tmp_path / "v.mp4") == tmp_path / "v.mp4"
    assert check_video_path("v.MP4").name == "v.MP4"
    with pytest.raises(MjraceError, match="does not exist"):
        check_video_path(tmp_path / "missing" / "v.mp4")
    for bad in ("v.avi", "v", str(tmp_path / "v.mp4.txt")):
        with pytest.raises(MjraceError, match=r"\.mp4"):
            check_video_path(bad)


def test_video_config_rejects_bad_settings():
    VideoConfig(width=160, height=90, fps=10, camera="overhead")
    for kw in ({"width": 0}, {"height": -90}, {"fps": 0}, {"camera": "drone"}):
        with pytest.raises(ConfigError):
            VideoConfig(**kw)


def _bad_csv(tmp_path: Path) -> str:
    p = tmp_path / "bad.csv"
    p.write_text("# x_m,y_m,w_tr_right_m,w_tr_left_m\n0,0,3,3\n10,0,3\n10,10,3,3\n0,10,3,3\n")
    return str(p)


@pytest.mark.parametrize("args, message", [
    (["--agents", "lqr,nosuchagent"], "unknown agent"),
    (["--track", "nosuchtrack"], "unknown track"),
    (["--track", "{tmp}/missing.csv"], "no such track file"),
    (["--track", "{bad_csv}"], "line 3"),
    (["--laps", "0"], "--laps must be >= 1"),
    (["--car", "nosuchcar"], "unknown car"),
    (["--video", "{tmp}/missing/v.mp4"], "does not exist"),
    (["--video", "{tmp}/v.avi"], ".mp4"),
    (["--video", "{tmp}/v.mp4", "--fps", "0"], "fps"),
    (["--video", "{tmp}/v.mp4", "--size", "0x90"], "size"),
    (["--video", "{tmp}/v.mp4", "--size", "wide"], "--size"),
    (["--json", "{tmp}/missing/r.json"], "does not exist"),
])
def test_cli_race_bad_input_exits_2_with_one_line(args, message, tmp_path, capsys):
    args = [a.format(tmp=tmp_path, bad_csv=_bad_csv(tmp_path)) for a in args]
    rc = main(["race", "--track", "oval", "--agents", "lqr", "--laps", "1", "--no-progress", *args])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("mjrace: error: ") and message in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.glob("*.mp4")) and not list(tmp_path.glob("*.json"))


def test_cli_usage_errors_exit_2(capsys):
    for args in (["race", "--camera", "drone"], ["race", "--laps", "x"], ["race", "--agents", ","]):
        with pytest.raises(SystemExit) as exc:
            main(args)
        assert exc.value.code == 2
    assert "Traceback" not in capsys.readouterr().err


def test_python_m_mjrace_reports_errors_without_traceback():
    proc = subprocess.run([sys.executable, "-m", "mjrace", "race", "--agents", "nosuchagent"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.startswith("mjrace: error: unknown agent") and "Traceback" not in proc.stderr


# ---------------------------------------------------------------------------------- tournaments


def test_schedule_covers_every_pair_and_alternates_sides():
    cfg = TournamentConfig(agents=("a", "b", "c"), tracks=("t0", "t1"), races_per_pair=3, seed=5)
    races = schedule(cfg)
    assert len(races) == 2 * 3 * 3
    assert len({r["id"] for r in races}) == len(races)
    ab = [r for r in races if r["track"] == "t0" and set(r["agents"]) == {"a", "b"}]
    assert [tuple(r["agents"]) for r in ab] == [("a", "b"), ("b", "a"), ("a", "b")]
    assert [r["seed"] for r in ab] == [5, 6, 7]


def test_method_pairs_go_through_every_seed_combination_on_both_sides():
    """``pairs="methods"``: seeds of one method never race each other; each pair of methods
    races ``races_per_pair`` times over the set (``per_track=False``), through all nine seed
    combinations, each from both sides, the tracks in turn."""
    agents = ("ours-seed0", "ours-seed1", "ours-seed2", "e2e-seed2", "e2e-seed0", "e2e-seed1", "mcts-lqr")
    cfg = TournamentConfig(agents=agents, tracks=("t0", "t1"), races_per_pair=20, pairs="methods", per_track=False)
    races = schedule(cfg)
    assert len(races) == 3 * 20 and len({r["id"] for r in races}) == len(races)
    method = {a: a.split("-seed")[0] for a in agents}
    assert all(method[x] != method[y] for x, y in (r["agents"] for r in races))
    oe = [r for r in races if r["id"].split("|")[1:3] == ["ours", "e2e"]]
    assert len(oe) == 20
    firsts = [tuple(sorted(r["agents"])) for r in oe[:18]]
    assert len(set(firsts)) == 9 and all(firsts.count(c) == 2 for c in set(firsts))
    for a, b in zip(oe[0:18:2], oe[1:18:2]):  # a start's two races: the same cars, sides swapped
        assert tuple(b["agents"]) == tuple(reversed(a["agents"])) and a["track"] == b["track"]
    for r in races:
        assert sum(tuple(q["agents"])[0] == r["agents"][0] for q in races if set(q["agents"]) == set(r["agents"])) \
            == sum(tuple(q["agents"])[1] == r["agents"][0] for q in races if set(q["agents"]) == set(r["agents"]))
    assert [r["track"] for r in oe].count("t0") == 10
    seen = {r["track"] for r in oe if "ours-seed1" in r["agents"]}
    assert seen == {"t0", "t1"}  # no seed combination keeps to one track
    mc = [r for r in races if r["id"].split("|")[1:3] == ["ours", "mcts-lqr"]]
    assert {a for r in mc for a in r["agents"]} == {"ours-seed0", "ours-seed1", "ours-seed2", "mcts-lqr"}
    with pytest.raises(ConfigError, match="two methods"):
        schedule(TournamentConfig(agents=("ours-seed0", "ours-seed1"), pairs="methods"))
    with pytest.raises(ConfigError, match="pairs"):
        TournamentConfig(pairs="seeds")


def test_method_pairs_resume_races_again_whose_seeds_changed(tmp_path, monkeypatch):
    """A race id of method pairs names the methods; when the agent list changes (a seed added),
    the races whose cars changed are raced again and the others are kept."""
    cfg = TournamentConfig(agents=("lqr-seed0", "pure-pursuit-seed0"), tracks=("oval",), races_per_pair=4,
                           laps=1, pairs="methods")
    calls: list = []
    monkeypatch.setattr(tournament, "run_race", _fake_race(calls))
    assert run_tournament(cfg, tmp_path, progress=False)["n_races"] == 4 and len(calls) == 4
    calls.clear()
    s = run_tournament(dataclasses.replace(cfg, agents=("lqr-seed0", "lqr-seed1", "pure-pursuit-seed0")),
                       tmp_path, progress=False)
    assert s["n_races"] == 4
    assert [set(a) for a, _ in calls] == [{"lqr-seed1", "pure-pursuit-seed0"}] * 2  # the second start
    assert s["agents"]["lqr-seed1"]["races"] == 2 and s["agents"]["lqr-seed0"]["races"] == 2


def test_cli_tournament_races_over_the_set(tmp_path, monkeypatch, capsys):
    """``--races-over-set``: ``--races`` per pair over all tracks, one start (both sides) per track
    in turn; ``--pairs methods`` with unseeded agents is every pair of agents."""
    calls: list = []
    monkeypatch.setattr(tournament, "run_race", _fake_race(calls))
    out = tmp_path / "t"
    assert main(["tournament", "--agents", "lqr,pure-pursuit,mcts-lqr", "--tracks", "test-0,generated:1:seed=60000",
                 "--races", "4", "--races-over-set", "--pairs", "methods", "--laps", "1", "--out", str(out),
                 "--no-progress"]) == 0
    recs = [json.loads(ln) for ln in (out / "races.jsonl").read_text().splitlines()]
    assert len(recs) == 3 * 4
    gen = str(out / "tracks" / "gen-ccw-moderate-60000.csv")  # a track set's generated track, written once
    assert [r["track"] for r in recs[:4]] == ["test-0", "test-0", gen, gen]
    from mjrace.tracks import load_track

    assert load_track(gen).length > 0
    assert json.loads((out / "config.json").read_text())["per_track"] is False
    capsys.readouterr()


def _record(rid: str, agents, winner: str | None, laps=(10.0,)) -> dict:
    cars = []
    for k, a in enumerate(agents):
        won = a == winner
        cars.append({"agent": a, "position": 1 if won else 2, "lap_times_s": list(laps),
                     "mean_raceline_distance_m": 0.5 + k, "wall_collisions": k,
                     "opponent_collisions_from_behind": 1 - k, "illegal_lane_changes": 0})
    return {"id": rid, "winner": winner, "cars": cars}


def test_summarize_counts_wins_and_means():
    recs = [_record("1", ("x", "y"), "x", laps=(10.0, 12.0)), _record("2", ("y", "x"), "x"),
            _record("3", ("x", "y"), "y"), _record("4", ("x", "y"), None)]
    s = summarize(recs, ("x", "y"))
    assert s["n_races"] == 4
    assert s["wins"] == {"x": {"x": 0, "y": 2}, "y": {"x": 1, "y": 0}}
    x = s["agents"]["x"]
    assert (x["races"], x["wins"], x["win_rate"]) == (4, 2, 0.5)
    assert x["mean_lap_time_s"] == pytest.approx((10 + 12 + 10 + 10 + 10) / 5)
    assert x["mean_raceline_distance_m"] == pytest.approx((0.5 + 1.5 + 0.5 + 0.5) / 4)
    assert x["wall_collisions"] == 1 and x["opponent_collisions_from_behind"] == 3


def test_cli_tournament_writes_as_it_goes_and_resumes(tmp_path, monkeypatch, capsys):
    out = tmp_path / "tour"
    args = ["tournament", "--agents", "mcts-lqr,lqr", "--tracks", "test-0", "--races", "2",
            "--laps", "1", "--out", str(out), "--no-progress"]
    real, seen = tournament.run_race, []

    def spy(setup, **kw):
        log = out / "races.jsonl"
        seen.append((setup.agents, setup.seed, len(log.read_text().splitlines()) if log.exists() else 0))
        return real(setup, **kw)

    monkeypatch.setattr(tournament, "run_race", spy)
    assert main(args) == 0
    # Each race starts with every earlier one already on disk; car 0 alternates.
    assert seen == [(("mcts-lqr", "lqr"), 0, 0), (("lqr", "mcts-lqr"), 1, 1)]
    recs = [json.loads(ln) for ln in (out / "races.jsonl").read_text().splitlines()]
    assert [r["id"] for r in recs] == ["test-0|mcts-lqr|lqr|0", "test-0|mcts-lqr|lqr|1"]
    assert all(c["laps_completed"] == 1 for r in recs for c in r["cars"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_races"] == 2
    for a in ("mcts-lqr", "lqr"):
        row = summary["agents"][a]
        assert row["races"] == 2
        assert row["wins"] == sum(r["winner"] == a for r in recs)
        laps = [t for r in recs for c in r["cars"] if c["agent"] == a for t in c["lap_times_s"]]
        assert row["mean_lap_time_s"] == pytest.approx(sum(laps) / len(laps))
    md = (out / "summary.md").read_text()
    assert md.startswith("| agent | races | wins |")
    assert any(ln.startswith("| mcts-lqr | 2 | ") for ln in md.splitlines())
    assert "Wins (row beat column):" in md
    capsys.readouterr()

    # Run again on the same folder: nothing is raced again, the summary is the same.
    def no_race(setup, **kw):
        raise AssertionError(f"race re-run: {setup}")

    monkeypatch.setattr(tournament, "run_race", no_race)
    assert main(args) == 0
    assert (out / "summary.md").read_text() == md
    assert len((out / "races.jsonl").read_text().splitlines()) == 2
    assert "| mcts-lqr | 2 |" in capsys.readouterr().out


def _fake_race(calls, fail_at=None):
    def fake(setup, **kw):
        calls.append((setup.agents, setup.seed))
        if fail_at is not None and len(calls) == fail_at:
            raise KeyboardInterrupt
        rec = _record("", setup.agents, setup.agents[setup.seed % 2])
        del rec["id"]
        return {"track": setup.track, "laps": setup.laps, "seed": setup.seed, **rec}

    return fake


def test_tournament_resumes_after_a_kill_and_a_cut_line(tmp_path, monkeypatch):
    cfg = TournamentConfig(agents=("lqr", "pure-pursuit"), tracks=("oval",), races_per_pair=4, laps=1)
    calls: list = []
    monkeypatch.setattr(tournament, "run_race", _fake_race(calls, fail_at=3))
    with pytest.raises(KeyboardInterrupt):
        run_tournament(cfg, tmp_path, progress=False)
    log = tmp_path / "races.jsonl"
    assert len(log.read_text().splitlines()) == 2  # the two finished races are on disk
    with log.open("a") as f:
        f.write('{"id": "oval|lqr|pure-pursuit|2", "winn')  # killed in the middle of a write
    calls.clear()
    monkeypatch.setattr(tournament, "run_race", _fake_race(calls))
    s = run_tournament(cfg, tmp_path, progress=False)
    assert [seed for _, seed in calls] == [2, 3]  # only the unfinished races
    assert s["n_races"] == 4
    calls.clear()
    s = run_tournament(cfg, tmp_path, progress=False)
    assert calls == [] and s["n_races"] == 4
    assert set(race_runner.read_race_log(log)) == {r["id"] for r in schedule(cfg)}
    # More races per pair: only the new ones are raced.
    s = run_tournament(dataclasses.replace(cfg, races_per_pair=5), tmp_path, progress=False)
    assert [seed for _, seed in calls] == [4] and s["n_races"] == 5
    # Fewer races per pair: the extra races stay on disk but leave the summary.
    calls.clear()
    s = run_tournament(dataclasses.replace(cfg, races_per_pair=2), tmp_path, progress=False)
    assert calls == [] and s["n_races"] == 2 and s["n_races_on_disk_not_scheduled"] == 3
    assert sum(row["races"] for row in s["agents"].values()) == 4  # 2 races x 2 cars
    assert len(race_runner.read_race_log(log)) == 5


def test_tournament_in_worker_processes_gives_the_same_races(tmp_path):
    """--workers 2 races in spawned processes: the same records (by id) as one process."""
    cfg = TournamentConfig(agents=("lqr", "pure-pursuit"), tracks=("oval",), races_per_pair=2, laps=1)
    serial = run_tournament(cfg, tmp_path / "one", progress=False)
    par = run_tournament(dataclasses.replace(cfg, workers=2), tmp_path / "two", progress=False)
    assert par == serial and serial["n_races"] == 2
    assert race_runner.read_race_log(tmp_path / "one" / "races.jsonl") == race_runner.read_race_log(tmp_path / "two" / "races.jsonl")


def test_tournament_refuses_to_resume_other_settings(tmp_path, monkeypatch):
    cfg = TournamentConfig(agents=("lqr", "pure-pursuit"), tracks=("oval",), races_per_pair=1, laps=1)
    calls: list = []
    monkeypatch.setattr(tournament, "run_race", _fake_race(calls))
    run_tournament(cfg, tmp_path, progress=False)
    for change in ({"laps": 3}, {"seed": 7}, {"car": "formula"}):
        with pytest.raises(ConfigError, match=next(iter(change))):
            run_tournament(dataclasses.replace(cfg, **change), tmp_path, progress=False)
    assert len(calls) == 1
    (tmp_path / "file").write_text("")
    with pytest.raises(ConfigError, match="not a folder"):
        run_tournament(cfg, tmp_path / "file", progress=False)


@pytest.mark.parametrize("args, message", [
    (["--agents", "lqr,nosuchagent"], "unknown agent"),
    (["--agents", "lqr"], "at least two agents"),
    (["--tracks", "oval,nosuchtrack"], "unknown item 'nosuchtrack'"),
    (["--tracks", "generated:2:seed=5"], "generated"),
    (["--races", "0"], ">= 1"),
    (["--laps", "0"], ">= 1"),
    (["--car", "nosuchcar"], "unknown car"),
    (["--workers", "0"], "workers must be >= 1"),
    (["--address", "127.0.0.1:6379"], "use it with --backend ray"),
    (["--backend", "ray", "--workers", "2"], "--workers sets the local backend"),
    (["--backend", "ray", "--address", "127.0.0.1:1"], "cannot reach the Ray cluster at '127.0.0.1:1'"),
    (["--backend", "ray", "--retries", "-1"], "retries must be >= 0"),
])
def test_cli_tournament_bad_input_exits_2(args, message, tmp_path, capsys):
    out = tmp_path / "tour"
    rc = main(["tournament", "--agents", "lqr,pure-pursuit", "--tracks", "oval", "--races", "1",
               "--laps", "1", "--out", str(out), "--no-progress", *args])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("mjrace: error: ") and message in err
    assert "Traceback" not in err
    assert not out.exists()


def test_race_start_side_can_be_fixed():
    from mjrace.errors import MjraceError
    from mjrace.eval.race_runner import RaceSetup, run_race

    for side in ("left", "right"):
        for seed in (0, 1):
            res = run_race(RaceSetup(track="oval", agents=("pure-pursuit", "pure-pursuit"), laps=1,
                                     seed=seed, start_side=side, time_limit_factor=0.2,
                                     time_limit_extra_s=0.5), progress=False)
            sides = [c["start_side"] for c in res["cars"]]
            assert sides == [side, "right" if side == "left" else "left"]
    with pytest.raises(MjraceError, match="start_side"):
        run_race(RaceSetup(track="oval", agents=("lqr",), start_side="middle"), progress=False)


def test_evaluate_policies_script_balances_start_sides(load_script):
    """scripts/evaluate_policies.py: odd seeds start the policy on the right, even on the left."""
    mod = load_script("evaluate_policies")
    right = mod._one("race", "pure-pursuit", "lqr", "oval", 1, 1)
    assert right["start_side"] == "right" and right["seed"] == 1 and right["winner"] in ("pure-pursuit", "lqr")
    alone = mod._one("alone", "pure-pursuit", "lqr", "oval", 0, 1)
    assert alone["laps"] == 1 and alone["ratio"] > 0.5 and alone["end_reason"] == "race_finished"


def test_default_race_is_the_papers_and_clean(tmp_path, capsys):
    """`mjrace race` with no arguments races ours against mcts-lqr over 3 laps on test-0, and
    neither car touches a wall (issue: the default race finishes with 0 wall contacts)."""
    out = tmp_path / "race.json"
    assert main(["race", "--json", str(out), "--no-progress"]) == 0
    result = json.loads(out.read_text())
    assert [c["agent"] for c in result["cars"]] == ["ours", "mcts-lqr"]
    assert result["laps"] == 3 and result["track"] == "test-0"
    for car in result["cars"]:
        assert car["laps_completed"] == 3, car
        assert car["wall_collisions"] == 0, car
    assert "ours" in capsys.readouterr().out
