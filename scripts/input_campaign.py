"""Hostile-input campaign through the real command line: mutated experiment files (``fleet run``),
rig configurations (``fleet rig``), lab security files (``fleet router``), sweep files
(``fleet sweep``) and crafted run folders (``fleet export``, ``report``, ``identify``, ``replay``,
``dashboard DIR``), each command in its own subprocess under RLIMIT_AS, killed after 30 s.

Passes when no command shows a traceback, runs longer than 30 s or peaks above 2 GiB resident
(ru_maxrss of the child). A service that printed its ready line, and a replay whose progress bar
shows published ticks (a replay lasts as long as its log asks), count as started: they are stopped
with SIGTERM and must end within 10 s. Prints the totals per kind and writes them with every
failure to ``--out``/campaign.json.

    python scripts/input_campaign.py --out /tmp/campaign            # 1000/300/300/300/100
    python scripts/input_campaign.py --out /tmp/campaign --scale 0.05   # a quick look
    python scripts/input_campaign.py --out /tmp/campaign --only folder  # one kind (the same cases)

The mutations are those of the fuzz targets (tests/test_config_fuzz.py, tests/test_fuzz_inputs.py,
tests/crafted_runs.py), drawn with ``random.Random(seed)``.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import signal
import socket
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from crafted_runs import FILE_CASES, NPZ_CASES, consistent_bomb, copy_run, craft, limited_run, members, write_npz  # noqa: E402
from test_config_fuzz import MUTANTS, _mutated_text, _paths  # noqa: E402
from test_fuzz_inputs import RIGS, SECURITY, SWEEPS  # noqa: E402

LIMIT_S, LIMIT_RSS = 30.0, 2 * 1024**3
COUNTS = {"experiment": 1000, "rig": 300, "security": 300, "sweep": 300, "folder": 100}
#: a replay lasts as long as its log asks (at --speed 100, a valid 1 GiB log still takes minutes): it passes
#: once its progress bar shows published ticks (and is then stopped), or when it ends by itself in time
REPLAYING = re.compile(r"\| *[1-9][0-9]*/[0-9]+ \[")
FLEET = [sys.executable, "-m", "fleet.cli"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def shortened(doc: dict) -> dict:
    """An experiment of at most 1 s with its first strategy only (the campaign is about input, not flight)."""
    doc = json.loads(json.dumps(doc))
    doc["run"]["duration"] = min(float(doc["run"].get("duration", 1.0)), 1.0)
    design = doc.get("design")
    if isinstance(design, dict) and design.get("strategies"):
        first = next(iter(design["strategies"]))
        design["strategies"] = {first: design["strategies"][first]} if isinstance(design["strategies"], dict) \
            else [first]
        design["time_limit"] = 10
    doc["outputs"] = {"figures": False}
    return doc


def mutant(rng: random.Random, documents: dict) -> tuple[str, str, str]:
    name = rng.choice(sorted(documents))
    path = rng.choice([p for p in _paths(documents[name]) if p])
    return name, ".".join(map(str, path)), _mutated_text(documents[name], path, rng.choice(MUTANTS))


class Campaign:
    def __init__(self, out: Path, scale: float, seed: int, jobs: int, kinds: list[str] | None = None):
        self.out, self.seed, self.jobs = out, seed, jobs
        self.counts = {k: max(1, round(v * scale)) for k, v in COUNTS.items() if kinds is None or k in kinds}
        self.env = {"PYTHONPATH": str(ROOT), "PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": str(out),
                    "NUMBA_CACHE_DIR": os.environ.get("NUMBA_CACHE_DIR", str(out / "numba"))}
        self.results: dict[str, list[dict]] = {k: [] for k in self.counts}

    def run(self, kind: str, label: str, argv: list[str], ready: str | None = None, timeout: float = LIMIT_S) -> None:
        done = limited_run(argv, self.out, self.env, timeout=timeout, address_space=8 * 1024**3, ready=ready)
        failure = ("traceback" if done.traceback else "hang" if done.code is None else
                   "memory" if done.rss > LIMIT_RSS else None)
        self.results[kind].append({"case": label, "code": done.code, "wall": round(done.wall, 2),
                                   "rss_mib": round(done.rss / 1024**2), "failure": failure,
                                   "stderr": done.stderr[-1500:] if failure else done.stderr.strip()[-300:]})

    def rng(self, kind: str) -> random.Random:
        """The draws of one kind: the same cases whichever kinds run (``--only``)."""
        return random.Random(f"{self.seed}:{kind}")

    def cases(self) -> list[tuple]:
        work = self.out / "work"
        work.mkdir(parents=True, exist_ok=True)
        out = []
        experiments = {p.name: shortened(yaml.safe_load(p.read_text()))
                       for p in sorted((ROOT / "experiments").glob("*.yaml"))}
        rng = self.rng("experiment")
        for k in range(self.counts.get("experiment", 0)):
            name, where, text = mutant(rng, experiments)
            path = work / f"exp{k:04d}-{name}"
            path.write_text(text)
            out.append(("experiment", f"{name} at {where}", FLEET + ["run", str(path), "--out", str(work / f"exp{k}"),
                                                                       "--quiet"], None))
        rng = self.rng("rig")
        for k in range(self.counts.get("rig", 0)):
            name, where, text = mutant(rng, RIGS)
            path = work / f"rig{k:04d}-{name}"
            path.write_text(text)
            out.append(("rig", f"{name} at {where}", FLEET + [
                "rig", "--id", "heli1", "--vehicle", "tandem3dof", "--fleet", f"campaign{k}", "--rig-config", str(path),
                "--connect", f"tcp/127.0.0.1:{self.router}", "--connect-timeout", "10"], "heli1: waiting to be armed"))
        lab = self.lab() if "security" in self.counts else None
        rng = self.rng("security")
        for k in range(self.counts.get("security", 0)):
            name, where, text = mutant(rng, SECURITY)
            path = lab / f"sec{k:04d}-{name}"
            path.write_text(text)
            out.append(("security", f"{name} at {where}", FLEET + [
                "router", "--security", str(path), "--listen", f"tcp/127.0.0.1:{free_port()}"], "fleet router: listening on"))
        sweep_exp = work / "sweep-experiment.yaml"
        sweep_exp.write_text(yaml.safe_dump(shortened(yaml.safe_load(
            (ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())) | {}))
        rng = self.rng("sweep")
        for k in range(self.counts.get("sweep", 0)):
            name, where, text = mutant(rng, SWEEPS)
            path = work / f"sweep{k:04d}-{name}"
            path.write_text(text)
            out.append(("sweep", f"{name} at {where}", FLEET + [
                "sweep", str(sweep_exp), "--over", str(path), "--out", str(work / f"sweep{k}"), "--engine", "serial",
                "--no-figures", "--quiet"], None))
        for label, folder in (self.folders(work) if "folder" in self.counts else []):
            for command, ready in ((["export", str(folder), "--format", "mcap", "--quiet"], None),
                                   (["report", str(folder), "--quiet"], None),
                                   (["identify", str(folder), "--vehicle", "heli2", "--params", "m_h", "--quiet"], None),
                                   (["replay", str(folder), "--speed", "100", "--fleet", f"replay{free_port()}",
                                     "--connect", f"tcp/127.0.0.1:{self.router}"], REPLAYING),
                                   (["dashboard", str(folder), "--listen", f"127.0.0.1:{free_port()}"],
                                    "fleet dashboard: http")):
                out.append(("folder", f"{label}: {command[0]}", FLEET + command, ready))
        return out

    def lab(self) -> Path:
        from certs import make_pki

        lab = self.out / "lab"
        make_pki(lab / "certs", clients=("controller",))
        (lab / "secrets").mkdir(exist_ok=True)
        (lab / "secrets" / "users.txt").write_text("controller:c0ntroller-Pw-91\n")
        (lab / "secrets" / "users.txt").chmod(0o600)
        return lab

    def folders(self, work: Path) -> list[tuple[str, Path]]:
        """The crafted run folders: every crafted case, two zip bombs over the limit, a large valid log,
        and the rest crafted cases with random bytes of log.npz damaged."""
        exp = work / "folder-experiment.yaml"
        doc = shortened(yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text()))
        doc["run"].update(duration=2.0, control_rate=200)
        exp.write_text(yaml.safe_dump(doc))
        real = work / "real"
        done = limited_run(FLEET + ["run", str(exp), "--out", str(real), "--quiet"], self.out, self.env, timeout=300)
        assert done.code == 0, done.stderr
        folders = []
        for case in sorted(NPZ_CASES) + sorted(FILE_CASES):
            folders.append((case, craft(real, work / f"folder-{len(folders)}", case)))
        for gib in (1.5, 4.0):
            folder = copy_run(real, work / f"folder-{len(folders)}")
            write_npz(folder / "log.npz", members(real / "log.npz"), {"x.npy": (int(gib * 1024**3 / 8 / 54), 3, 18)})
            folders.append((f"zip bomb {gib} GiB", folder))
        folders.append(("valid log of 256 MiB", consistent_bomb(real, work / f"folder-{len(folders)}", 256 * 1024**2)))
        cases, rng = sorted(NPZ_CASES) + sorted(FILE_CASES), self.rng("folder")
        while len(folders) < self.counts["folder"]:
            case = rng.choice(cases)
            folder = craft(real, work / f"folder-{len(folders)}", case)
            data = bytearray((folder / "log.npz").read_bytes())
            for _ in range(rng.randint(1, 4)):
                data[rng.randrange(len(data))] = rng.randrange(256)
            (folder / "log.npz").write_bytes(bytes(data))
            folders.append((f"{case}, damaged bytes", folder))
        return folders[: self.counts["folder"]]

    def main(self) -> int:
        import subprocess

        self.router = free_port()
        router = subprocess.Popen(FLEET + ["router", "--listen", f"tcp/127.0.0.1:{self.router}"], env=self.env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        t0 = time.perf_counter()
        try:
            cases = self.cases()
            self.rng("order").shuffle(cases)  # every kind in every part of the run (the totals are written every 100)
            print(f"{len(cases)} commands", flush=True)
            with ThreadPoolExecutor(self.jobs) as pool:
                for n, _ in enumerate(pool.map(lambda c: self.run(*c), cases), 1):
                    if n % 100 == 0:
                        print(f"  {n}/{len(cases)} ({time.perf_counter() - t0:.0f} s)", flush=True)
                        self.write(time.perf_counter() - t0)
        finally:
            router.terminate()
            router.wait(timeout=30)
        return self.write(time.perf_counter() - t0)

    def write(self, seconds: float) -> int:
        totals = {}
        for kind, rows in self.results.items():
            if not rows:
                continue
            totals[kind] = {"commands": len(rows), "exit 0 or started": sum(r["code"] == 0 for r in rows),
                            "clear error": sum(r["code"] not in (0, None) and not r["failure"] for r in rows),
                            "tracebacks": sum(r["failure"] == "traceback" for r in rows),
                            "hangs": sum(r["failure"] == "hang" for r in rows),
                            "over 2 GiB": sum(r["failure"] == "memory" for r in rows),
                            "max wall s": max(r["wall"] for r in rows), "max rss MiB": max(r["rss_mib"] for r in rows)}
        failures = [dict(kind=k, **r) for k, rows in self.results.items() for r in rows if r["failure"]]
        (self.out / "campaign.json").write_text(json.dumps({"seconds": seconds, "totals": totals,
                                                            "failures": failures, "results": self.results}, indent=1))
        for kind, t in totals.items():
            print(f"{kind:<11} " + ", ".join(f"{k} {v}" for k, v in t.items()))
        print(f"{len(failures)} failures in {seconds:.0f} s; details in {self.out / 'campaign.json'}")
        return 1 if failures else 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="working directory (created)")
    parser.add_argument("--scale", type=float, default=1.0, help="fraction of the default counts (default 1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2, help="commands at a time (default 2)")
    parser.add_argument("--only", nargs="+", choices=sorted(COUNTS), metavar="KIND",
                        help=f"run these kinds only ({', '.join(COUNTS)}; default all): each kind draws the same "
                             "cases whichever others run, so one kind can be rerun alone")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # SIGTERM stops it like Ctrl-C: the router ends too
    sys.exit(Campaign(args.out.resolve(), args.scale, args.seed, args.jobs, args.only).main())
