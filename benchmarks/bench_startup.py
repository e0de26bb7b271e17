"""What a user waits for: start-up of the command line and the overhead of a run.

Every figure is measured in this run, as wall time and as CPU time (user + system of the child,
from ``resource.getrusage(RUSAGE_CHILDREN)``; stable on a noisy host), median of ``REPEATS`` runs:

* the interpreter's own floor (``python -c pass``) and ``python -c "import numpy"``;
* ``fleet --help`` (target <= 0.3 s) and ``fleet model tandem3dof`` on a warm cache (target <= 0.8 s);
* a 1 s and a 30 s run of the elevation step (N = 3, serial, figures off): the end-to-end speed a user
  sees, (30 s - 1 s) / (wall(30 s) - wall(1 s)) (target >= 300x real time), and the overhead outside
  the simulation, wall(1 s) - floor - simulation of 1 s (target <= 0.5 s);
* the same 30 s run with its figure, for comparison;
* whether a second process compiles anything (numba's compile events, target: none).

Run: ``python3 benchmarks/bench_startup.py``.
"""

from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
REPEATS = 5


def timed(cmd: list[str], cwd: Path) -> tuple[float, float]:
    """(wall s, CPU s) of one child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=cwd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def median(cmd: list[str], cwd: Path) -> tuple[float, float]:
    runs = [timed(cmd, cwd) for _ in range(REPEATS)]
    return statistics.median(w for w, _ in runs), statistics.median(c for _, c in runs)


def experiment(tmp: Path, duration: float, figures: bool) -> Path:
    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc["run"]["duration"] = duration
    doc["design"]["strategies"] = ["serial"]
    doc["outputs"] = {"figures": figures}
    path = tmp / f"e{duration:g}{'-fig' if figures else ''}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def compiles_in_a_fresh_process(path: Path, tmp: Path) -> int:
    probe = ("import sys\nfrom numba.core.event import install_recorder\nfrom fleet.cli import main\n"
             "with install_recorder('numba:compile') as rec:\n"
             f"    main(['run', {str(path)!r}, '--out', {str(tmp / 'probe')!r}, '--quiet'])\n"
             "print(len(rec.buffer))")
    out = subprocess.run([sys.executable, "-c", probe], cwd=tmp, capture_output=True, text=True, check=True)
    return int(out.stdout.strip().splitlines()[-1])


def main() -> None:
    fleet = [sys.executable, "-m", "fleet"]
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        e1, e30, e30f = experiment(tmp, 1, False), experiment(tmp, 30, False), experiment(tmp, 30, True)
        subprocess.run(fleet + ["run", str(e30f), "--out", str(tmp / "warm"), "--quiet"], cwd=tmp, check=True)
        rows = {
            "python -c pass (floor)": median([sys.executable, "-c", "pass"], tmp),
            "python -c 'import numpy'": median([sys.executable, "-c", "import numpy"], tmp),
            "fleet --help": median(fleet + ["--help"], tmp),
            "fleet model tandem3dof": median(fleet + ["model", "tandem3dof"], tmp),
            "fleet run, 1 s": median(fleet + ["run", str(e1), "--out", str(tmp / "o1"), "--quiet"], tmp),
            "fleet run, 30 s": median(fleet + ["run", str(e30), "--out", str(tmp / "o30"), "--quiet"], tmp),
            "fleet run, 30 s with figure": median(fleet + ["run", str(e30f), "--out", str(tmp / "o30f"), "--quiet"], tmp),
        }
        compiles = compiles_in_a_fresh_process(e30, tmp)
    print(f"{'command':<32}{'wall s':>9}{'CPU s':>9}")
    for label, (wall, cpu) in rows.items():
        print(f"{label:<32}{wall:>9.3f}{cpu:>9.3f}")
    floor = rows["python -c pass (floor)"][0]
    w1, w30 = rows["fleet run, 1 s"][0], rows["fleet run, 30 s"][0]
    c1, c30 = rows["fleet run, 1 s"][1], rows["fleet run, 30 s"][1]
    speed = 29.0 / max(w30 - w1, 1e-9)
    sim_1s = (w30 - w1) / 29.0
    print(f"\nend-to-end speed (30 s - 1 s) / (wall30 - wall1): {speed:.0f}x real time (target >= 300x); "
          f"by CPU: {29.0 / max(c30 - c1, 1e-9):.0f}x")
    print(f"overhead outside the simulation: wall(1 s) - floor - 1 s of simulation = {w1 - floor - sim_1s:.3f} s "
          f"(target <= 0.5 s; includes imports)")
    print(f"fleet --help: {rows['fleet --help'][0]:.3f} s (target <= 0.3 s); fleet model: "
          f"{rows['fleet model tandem3dof'][0]:.3f} s (target <= 0.8 s)")
    print(f"numba compilations in a second process: {compiles} (target 0)")
    print(f"load average during the benchmark: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")


if __name__ == "__main__":
    main()
