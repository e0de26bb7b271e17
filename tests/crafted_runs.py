"""Crafted run folders (for the hostile tests, the fuzz targets and benchmarks/input_campaign.py):
a real run folder with its ``log.npz`` rewritten member by member, zip bombs, pickled object arrays,
truncated and empty members, odd meta, hostile YAML and JSON beside it."""

from __future__ import annotations

import io
import json
import re
import shutil
import zipfile
from pathlib import Path

import numpy as np
from numpy.lib import format as npy

CHUNK = bytes(8 * 1024 * 1024)


def members(npz: Path) -> dict[str, bytes]:
    """The raw .npy bytes of every member of a log.npz."""
    with zipfile.ZipFile(npz) as z:
        return {info.filename: z.read(info) for info in z.infolist()}


def npy_bytes(array: np.ndarray, allow_pickle: bool = False) -> bytes:
    buf = io.BytesIO()
    npy.write_array(buf, np.asanyarray(array), allow_pickle=allow_pickle)
    return buf.getvalue()


def write_npz(path: Path, parts: dict[str, bytes], bombs: dict[str, tuple[int, ...]] | None = None) -> Path:
    """A log.npz of ``parts`` (member name -> raw bytes); ``bombs`` (member -> shape): those members
    are float64 zeros of that shape, deflated (about 1 MB per GB)."""
    bombs = bombs or {}
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=9) as z:
        for name, data in parts.items():
            if name in bombs:
                with z.open(name, "w", force_zip64=True) as f:
                    npy.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False, "shape": bombs[name]})
                    left = int(np.prod(bombs[name])) * 8
                    while left:
                        n = min(left, len(CHUNK))
                        f.write(CHUNK[:n])
                        left -= n
            else:
                z.writestr(name, data)
    return path


def copy_run(source: Path, target: Path) -> Path:
    shutil.copytree(source, target)
    return target


def meta_of(parts: dict[str, bytes]) -> dict:
    return json.loads(str(npy.read_array(io.BytesIO(parts["meta.npy"]))))


def with_meta(parts: dict[str, bytes], meta) -> dict[str, bytes]:
    return {**parts, "meta.npy": npy_bytes(np.array(json.dumps(meta)))}


def consistent_bomb(source: Path, target: Path, total_bytes: int) -> Path:
    """A copy of run folder ``source`` whose log has as many zero ticks as fit in ``total_bytes``
    (every array as long, shapes as the meta says): a log that is valid, just large and tiny on disk."""
    copy_run(source, target)
    parts = members(source / "log.npz")
    widths = {name: int(np.prod(npy.read_array(io.BytesIO(parts[f"{name}.npy"])).shape[1:]))
              for name in ("t", "r", "z", "c", "x", "u", "xi")}
    ticks = total_bytes // (8 * sum(widths.values()))
    shapes = {f"{name}.npy": (ticks, *npy.read_array(io.BytesIO(parts[f"{name}.npy"])).shape[1:]) for name in widths}
    write_npz(target / "log.npz", parts, shapes)
    return target


# ---------------------------------------------------------------- the crafted cases
def _pickled(parts):
    return {**parts, "x.npy": npy_bytes(np.array([{"__reduce__": "os.system"}, None], dtype=object), allow_pickle=True)}


def _truncated(parts):
    return {**parts, "z.npy": parts["z.npy"][: len(parts["z.npy"]) // 2]}


def _empty(parts):
    return {**parts, "u.npy": b""}


def _missing(parts):
    return {k: v for k, v in parts.items() if k != "xi.npy"}


def _meta(value):
    def build(parts):
        return {**parts, "meta.npy": npy_bytes(np.array(value if isinstance(value, str) else json.dumps(value)))}
    return build


def _meta_edit(**changes):
    def build(parts):
        return with_meta(parts, {**meta_of(parts), **changes})
    return build


def _array(name, value):
    def build(parts):
        return {**parts, f"{name}.npy": npy_bytes(np.asarray(value))}
    return build


def _times(transform):
    def build(parts):
        t = npy.read_array(io.BytesIO(parts["t.npy"]))
        return {**parts, "t.npy": npy_bytes(transform(t.copy()))}
    return build


#: name -> function of the real members returning the crafted members of log.npz
NPZ_CASES = {
    "pickled object array": _pickled,
    "truncated member": _truncated,
    "empty member": _empty,
    "missing member": _missing,
    "meta is a list": _meta([1, 2, 3]),
    "meta is a number": _meta(7),
    "meta nested 100000 deep": _meta("[" * 100_000 + "]" * 100_000),
    "meta not JSON": _meta("{vehicles: "),
    "meta without vehicles": lambda p: with_meta(p, {k: v for k, v in meta_of(p).items() if k != "vehicles"}),
    "meta vehicles not texts": _meta_edit(vehicles=[1, 2, 3]),
    "meta unknown type": _meta_edit(types=["tandem3dof", "warp-drive", "tandem3dof"]),
    "meta one vehicle more": _meta_edit(vehicles=["heli1", "heli2", "heli3", "heli4"]),
    "meta status a mapping": _meta_edit(status={"a": 1}),
    "meta states too many": _meta_edit(states=[["s"] * 50] * 3, state_units=[["rad"] * 50] * 3),
    "x of the wrong rank": _array("x", np.zeros(5)),
    "z of text": _array("z", np.array(["a", "b"])),
    "r of complex numbers": _array("r", np.zeros((401, 2), dtype=complex)),
    "infinite times": _times(lambda t: np.where(np.arange(t.size) == 5, np.inf, t)),
    "huge times": _times(lambda t: t * 1e300),
    "times backwards": _times(lambda t: t[::-1]),
    "all empty arrays": lambda p: {**{k: npy_bytes(np.zeros((0,) + npy.read_array(io.BytesIO(v)).shape[1:]))
                                      for k, v in p.items() if k != "meta.npy"}, "meta.npy": p["meta.npy"]},
}

#: name -> (file inside the folder, its text)
FILE_CASES = {
    "experiment.yaml python tag": ("experiment.yaml", "!!python/object/apply:os.system ['true']\n"),
    "experiment.yaml alias bomb": ("experiment.yaml", "a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(
        f"{chr(98 + k)}: &{chr(98 + k)} [{', '.join(['*' + chr(97 + k)] * 10)}]\n" for k in range(7))),
    "experiment.yaml nested": ("experiment.yaml", "a: " + "[" * 10000 + "]" * 10000 + "\n"),
    "experiment.yaml control character": ("experiment.yaml", "name: \x07\n"),
    "experiment.yaml a list": ("experiment.yaml", "- 1\n- 2\n"),
    "experiment.yaml other fleet": ("experiment.yaml", None),  # filled by craft(): a valid experiment of 2 vehicles
    "experiment.yaml huge duration": ("experiment.yaml", None),
    "report.json a list": ("report.json", "[1, 2]"),
    "report.json nested": ("report.json", "[" * 100_000 + "]" * 100_000),
    "report.json status a number": ("report.json", '{"status": 3}'),
    "report.json not JSON": ("report.json", "{status"),
    "run.json start 1e300": ("bus/run.json", '{"started": 1e300}'),
    "run.json not JSON": ("bus/run.json", "{"),
}


def craft(source: Path, target: Path, case: str) -> Path:
    """Run folder ``target``: a copy of ``source`` with the crafted change ``case`` (of NPZ_CASES or FILE_CASES)."""
    import yaml

    copy_run(source, target)
    if case in NPZ_CASES:
        write_npz(target / "log.npz", NPZ_CASES[case](members(source / "log.npz")))
        return target
    name, text = FILE_CASES[case]
    if text is None:
        doc = yaml.safe_load((source / "experiment.yaml").read_text())
        if case.endswith("other fleet"):
            doc["fleet"] = doc["fleet"][:2]
        else:
            doc["run"]["duration"] = 1e300
        text = yaml.safe_dump(doc)
    (target / name).parent.mkdir(parents=True, exist_ok=True)
    (target / name).write_text(text)
    return target


# ------------------------------------------------------------ running a command under limits
class Outcome:
    """What one limited command did: exit code (None: killed at the time limit), output, wall s, peak RSS bytes."""

    def __init__(self, code, stdout: str, stderr: str, wall: float, rss: int):
        self.code, self.stdout, self.stderr, self.wall, self.rss = code, stdout, stderr, wall, rss

    @property
    def traceback(self) -> bool:
        return "Traceback" in self.stderr


def limited_run(argv: list[str], cwd: Path, env: dict, timeout: float = 30.0, address_space: int = 6 * 1024**3,
                ready: str | re.Pattern | None = None) -> Outcome:
    """Run ``argv`` with RLIMIT_AS ``address_space`` bytes, killed (by its pid) after ``timeout`` s or,
    when ``ready`` is given, once that text (or a match of that pattern) shows on stdout or stderr (a
    server that started, a long command that shows progress: success). Peak RSS from the child's own
    rusage (os.wait4)."""
    import os
    import resource
    import signal
    import subprocess
    import tempfile
    import time

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (address_space, address_space))

    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(argv, cwd=cwd, env=env, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                                preexec_fn=cap, start_new_session=True)
        killed = False
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            seen = ready is not None and any(ready.search(text) if isinstance(ready, re.Pattern) else ready in text
                                             for text in (f.seek(0) or f.read() for f in (out, err)))
            if seen or time.perf_counter() - t0 > timeout:
                killed = not seen
                os.killpg(proc.pid, signal.SIGKILL if killed else signal.SIGTERM)
                stopping = time.perf_counter() + 10.0  # a started command must end within 10 s of SIGTERM
                while not (pid := os.wait4(proc.pid, os.WNOHANG))[0] and time.perf_counter() < stopping:
                    time.sleep(0.05)
                if not pid[0]:
                    killed = True
                    os.killpg(proc.pid, signal.SIGKILL)
                    pid = os.wait4(proc.pid, 0)
                pid, status, usage = pid
                break
            time.sleep(0.05)
        proc.returncode = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - t0
        out.seek(0)
        err.seek(0)
        code = None if killed else (0 if ready is not None and proc.returncode < 0 else proc.returncode)
        return Outcome(code, out.read(), err.read(), wall, usage.ru_maxrss * 1024)
