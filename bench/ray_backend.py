"""Wall time of a tournament on the Ray backend against the local process pool, in one run.

Prints JSON. The same tournament (default: 20 races of ``mcts-lqr`` against ``lqr`` on
``test-0``, 3 laps) is raced ``--repeats`` times on each backend, alternating, each time into a
fresh folder and from a cold start, as one command would:

* ``local_s``: the local pool (``--backend local --workers CPUS``), whose spawned processes the
  tournament starts (each imports mjrace);
* ``ray_s``: Ray tasks on a Ray that is already up, as with ``--address`` to a running cluster;
  the workers are started by the tournament (Ray starts them cold for each driver: each
  imports mjrace);
* ``ray_start_s``: starting Ray (and stopping it after the tournament), which ``--backend ray``
  without ``--address`` adds once per command.

Each figure is the median of its repeats (every repeat is listed too); ratios are against the
local median. On a machine shared with other work the wall times say less than the CPU
accounting beside them (Linux ``/proc``, every process this bench started, sampled twice a
second): ``cpu_s`` of the race workers and of Ray's own processes (GCS, raylet, agents: the
backend's real overhead) and ``runqueue_wait_s``, the time the race workers were ready to run
but waited for a core. ``same_results`` says whether every ``races.jsonl`` holds the same records and
every summary is equal. ``load_avg`` is the machine's 1-minute load before and after (other
work on the machine makes both backends slower alike, not the ratio exact).

    python bench/ray_backend.py [--races 20] [--agents mcts-lqr,lqr] [--track test-0] [--laps 3]
                                [--cpus 2] [--repeats 2] [--address 127.0.0.1:6379]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path


class ProcessSampler:
    """CPU and run-queue wait of this process's descendants, by kind (Linux ``/proc``)."""

    DAEMONS = ("gcs_server", "raylet", "ray::DashboardAgent", "ray::RuntimeEnvAgent", "ray::Dashboard")

    def __init__(self, period_s: float = 0.5) -> None:
        import threading

        self.period_s = period_s
        self.seen: dict[int, tuple[str, float, float]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    @staticmethod
    def _procs() -> dict[int, tuple[int, str, float, float]]:
        tick = os.sysconf("SC_CLK_TCK")
        out = {}
        for d in os.listdir("/proc"):
            if not d.isdigit():
                continue
            try:
                stat = open(f"/proc/{d}/stat").read()
                comm = open(f"/proc/{d}/comm").read().strip()
                wait = int(open(f"/proc/{d}/schedstat").read().split()[1]) / 1e9
            except OSError:
                continue
            fields = stat[stat.rindex(")") + 2:].split()
            out[int(d)] = (int(fields[1]), comm, (int(fields[11]) + int(fields[12])) / tick, wait)
        return out

    def _loop(self) -> None:
        me = os.getpid()
        while not self._stop.is_set():
            procs = self._procs()
            family = {me}
            grew = True
            while grew:
                new = {p for p, (pp, *_) in procs.items() if pp in family} - family
                family |= new
                grew = bool(new)
            for p in family - {me}:
                _, comm, cpu, wait = procs[p]
                kind = "ray_daemons" if comm in self.DAEMONS or comm == "python" and self._is_ray_helper(p) else "workers"
                self.seen[p] = (kind, cpu, wait)
            self._stop.wait(self.period_s)

    @staticmethod
    def _is_ray_helper(pid: int) -> bool:
        try:
            cmd = open(f"/proc/{pid}/cmdline").read()
        except OSError:
            return False
        return "/ray/" in cmd and "default_worker.py" not in cmd

    def __enter__(self) -> ProcessSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def totals(self) -> dict[str, dict[str, float]]:
        cpu: dict[str, float] = {}
        wait: dict[str, float] = {}
        for kind, c, w in self.seen.values():
            cpu[kind] = cpu.get(kind, 0.0) + c
            wait[kind] = wait.get(kind, 0.0) + w
        return {"cpu_s": cpu, "runqueue_wait_s": wait}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--races", type=int, default=20, help="races of the one pair on the one track")
    ap.add_argument("--agents", default="mcts-lqr,lqr")
    ap.add_argument("--track", default="test-0")
    ap.add_argument("--laps", type=int, default=3)
    ap.add_argument("--cpus", type=int, default=os.cpu_count() or 1,
                    help="local workers, and the CPUs of the Ray this starts (default: all cores)")
    ap.add_argument("--repeats", type=int, default=2, help="tournaments on each backend, alternating")
    ap.add_argument("--address", default=None, help="a running Ray cluster to use instead of starting one")
    args = ap.parse_args()

    from mjrace.eval.backends import LocalBackend, RayBackend
    from mjrace.eval.tournament import TournamentConfig, _done_ids, run_tournament

    agents = tuple(a for a in args.agents.split(",") if a)
    cfg = TournamentConfig(agents=agents, tracks=(args.track,), races_per_pair=args.races, laps=args.laps)
    tmp = Path(tempfile.mkdtemp(prefix="mjrace-bench-ray-"))
    load0 = os.getloadavg()[0]
    times: dict[str, list[float]] = {"local": [], "ray": [], "ray_start": []}
    summaries, records = [], []

    accounts: dict[str, list[dict]] = {"local": [], "ray": []}

    def timed(name: str, backend) -> float:
        t0 = time.perf_counter()
        summaries.append(run_tournament(cfg, tmp / name, progress=False, backend=backend))
        dt = time.perf_counter() - t0
        records.append(_done_ids(tmp / name / "races.jsonl"))
        return dt

    cluster_cpus = 0.0
    try:
        for k in range(args.repeats):
            with ProcessSampler() as sampler:
                times["local"].append(timed(f"local-{k}", LocalBackend(args.cpus)))
            accounts["local"].append(sampler.totals())
            ray = RayBackend(address=args.address, num_cpus=None if args.address else args.cpus)
            with ProcessSampler() as sampler:
                t0 = time.perf_counter()
                r = ray.start()
                start_s = time.perf_counter() - t0
                cluster_cpus = r.cluster_resources().get("CPU", 0.0)
                try:
                    times["ray"].append(timed(f"ray-{k}", ray))
                finally:
                    t0 = time.perf_counter()
                    ray.close()
                    times["ray_start"].append(start_s + time.perf_counter() - t0)
            accounts["ray"].append(sampler.totals())
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    med = {k: statistics.median(v) for k, v in times.items()}

    def median_account(kind: str) -> dict[str, dict[str, float]]:
        rows = accounts[kind]
        return {m: {k: round(statistics.median(r[m].get(k, 0.0) for r in rows), 2)
                    for k in sorted({k for r in rows for k in r[m]})} for m in ("cpu_s", "runqueue_wait_s")}

    print(json.dumps({
        "races": summaries[0]["n_races"], "agents": list(agents), "track": args.track, "laps": args.laps,
        "local_workers": args.cpus, "ray_cpus": cluster_cpus, "ray_address": args.address,
        "repeats": args.repeats, "local_s": round(med["local"], 2), "ray_s": round(med["ray"], 2),
        "ray_start_s": round(med["ray_start"], 2),
        "ratio": round(med["ray"] / med["local"], 3),
        "ratio_with_start": round((med["ray"] + med["ray_start"]) / med["local"], 3),
        "all_s": {k: [round(t, 2) for t in v] for k, v in times.items()},
        "local_processes": median_account("local"), "ray_processes": median_account("ray"),
        "same_results": all(r == records[0] for r in records) and all(s == summaries[0] for s in summaries),
        "failed_races": sum(len(s["failed_races"]) for s in summaries),
        "load_avg": [round(load0, 2), round(os.getloadavg()[0], 2)],
    }, indent=2))


if __name__ == "__main__":
    main()
