"""A backend from outside helilab: the in-process simulation, leaving a mark of every strategy it flew
(``OUT/flown-by-marked.txt``, one line per strategy) so that a test sees which backend a command used."""

from pathlib import Path

from fleet.backend import BackendKind, SimBackend, register


class MarkedBackend(SimBackend):
    name = "marked"

    def __init__(self, out: Path):
        self.out = Path(out)

    def fly(self, exp, strategy, K, laws, prep, progress):
        self.out.mkdir(parents=True, exist_ok=True)
        with open(self.out / "flown-by-marked.txt", "a") as f:
            f.write(strategy + "\n")
        return super().fly(exp, strategy, K, laws, prep, progress)


register(BackendKind("marked", lambda exp, options, out: MarkedBackend(out)))
