"""Every CLI failure a user can cause exits 2 with one line naming the problem, no traceback.

One row per mistake: missing and malformed files, a corrupt policy zip, unknown names, bad
numbers, impossible paths. Each must be refused before any race, training or file is made.
"""

from __future__ import annotations

import pytest

from mjrace.cli import main

BAD_CSV = "# x_m,y_m,w_tr_right_m,w_tr_left_m\n0,0,3,3\n10,0,three,3\n"


@pytest.fixture()
def files(tmp_path):
    (tmp_path / "bad.csv").write_text(BAD_CSV)
    (tmp_path / "corrupt.zip").write_bytes(b"PK\x03\x04 this is not a policy")
    (tmp_path / "notes.txt").write_text("hello")
    return tmp_path


CASES = [
    # (argv with {d} for the temp folder, a phrase the one line must contain)
    (["race", "--track", "{d}/missing.csv"], "no such track file"),
    (["race", "--track", "{d}/bad.csv"], "not a number"),
    (["race", "--track", "no-such-track"], "unknown track"),
    (["race", "--car", "no-such-car"], "unknown car"),
    (["race", "--agents", "no-such-agent,lqr"], "unknown agent"),
    (["race", "--agents", "{d}/corrupt.zip,lqr", "--laps", "1", "--no-progress"], "corrupt or not a policy"),
    (["race", "--laps", "0"], "--laps must be >= 1"),
    (["track", "generate", "--seed", "1", "--out", "{d}/g.csv", "--elevation", "-1"], "must be >= 0"),
    (["track", "generate", "--seed", "1", "--out", "{d}/g.csv", "--banking", "60"], "below 45 degrees"),
    (["track", "generate", "--seed", "1", "--out", "{d}/g.csv", "--max-grade", "0"], "must be positive"),
    (["race", "--laps", "three"], "invalid int value"),
    (["race", "--scale", "-2", "--track", "{d}/bad.csv"], "scale factor must be positive"),
    (["race", "--video", "{d}/race.avi"], "must end in .mp4"),
    (["race", "--video", "{d}/no-dir/race.mp4"], "does not exist"),
    (["race", "--video", "{d}/race.mp4", "--size", "big"], "--size must look like"),
    (["race", "--json", "{d}/no-dir/out.json"], "does not exist"),
    (["tournament", "--agents", "lqr", "--out", "{d}/t"], "at least two agents"),
    (["tournament", "--agents", "lqr,pure-pursuit", "--races", "0", "--out", "{d}/t"], "must be >= 1"),
    (["tournament", "--agents", "lqr,pure-pursuit", "--tracks", "nowhere", "--out", "{d}/t"], "unknown item 'nowhere'"),
    (["robustness", "--tracks", "nowhere", "--out", "{d}/t"], "track set 'nowhere': unknown item"),
    (["robustness", "--tracks", "generated:10:seed=0", "--out", "{d}/t"], "overlap the training seeds"),
    (["robustness", "--tracks", "dir:{d}", "--out", "{d}/t"], "not a number"),
    (["robustness", "--agents", "lqr,no-such-agent", "--out", "{d}/t"], "unknown agent"),
    (["robustness", "--pairs", "lqr-mcts", "--out", "{d}/t"], "is not a pair car0:car1"),
    (["robustness", "--agents", "lqr", "--pairs", "all", "--out", "{d}/t"], "needs at least two"),
    (["robustness", "--pair-laps", "0", "--out", "{d}/t"], "--pair-laps must be >= 1"),
    (["robustness", "--agents", "none", "--no-pairs", "--out", "{d}/t"], "both are empty"),
    (["track", "check", "{d}/bad.csv"], "not a number"),
    (["track", "check", "{d}/missing.csv"], "no such track file"),
    (["car", "show", "no-such-car"], "unknown car"),
    (["car", "validate", "--physics-dt", "-1"], "--physics-dt must be positive"),
    (["raceline", "{d}/missing.csv"], "no such track file"),
    (["train", "--method", "no-such-method", "--out", "{d}/run"], "unknown method"),
    (["select-checkpoint", "{d}/no-run"], "no-run"),
    (["no-such-command"], "invalid choice"),
]


@pytest.mark.parametrize("argv, phrase", CASES, ids=[" ".join(c[0][:3]) for c in CASES])
def test_cli_mistake_is_one_line_and_exit_2(argv, phrase, files, capsys):
    args = [a.replace("{d}", str(files)) for a in argv]
    try:
        rc = main(args)
    except SystemExit as exc:  # argparse's usage errors exit from inside parse_args
        rc = exc.code
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 2, (args, err)
    assert len(lines) == 1, f"{args}: expected one line, got:\n{err}"
    assert lines[0].startswith("mjrace") and "error:" in lines[0]
    assert phrase in lines[0], (phrase, lines[0])
    assert "Traceback" not in err
    assert not (files / "t").exists() and not (files / "run").exists()

