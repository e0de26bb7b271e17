"""The result table of a sweep: one row per (scenario, strategy), columns in
:mod:`fleet.sweep.evaluate`.

Rows arrive in parts (one per finished task), each written atomically as
``DIR/parts/part-<uuid>.parquet``, so a killed sweep keeps every finished row and a resumed one
skips them. :meth:`ResultTable.consolidate` writes ``DIR/results.parquet`` and
``DIR/results.csv`` (sorted by scenario and strategy), also atomically.
"""

from __future__ import annotations

import uuid
from pathlib import Path

from .write import atomic

HEAD = ("scenario", "strategy")


class ResultTable:
    def __init__(self, out: Path):
        self.out = Path(out)
        self.parts = self.out / "parts"
        self.parts.mkdir(parents=True, exist_ok=True)

    def append(self, rows: list[dict]) -> Path | None:
        """Write one part (atomically); returns its path."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        if not rows:
            return None
        table = pa.Table.from_pylist(_uniform(rows))
        return atomic(self.parts / f"part-{uuid.uuid4().hex}.parquet", lambda tmp: pq.write_table(table, tmp))

    def table(self):
        """Every finished row as one pyarrow Table (None when there is none)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        files = sorted(self.parts.glob("part-*.parquet"))
        if not files:
            return None
        # ParquetFile.read: the file as written, without read_table's dataset machinery (a third of its cost)
        return pa.concat_tables([pq.ParquetFile(f).read() for f in files], promote_options="permissive")

    def done(self) -> set[tuple[str, str]]:
        """(scenario, strategy) of every finished row."""
        t = self.table()
        if t is None:
            return set()
        return set(zip(t.column("scenario").to_pylist(), t.column("strategy").to_pylist()))

    def rows(self) -> list[dict]:
        t = self.table()
        return [] if t is None else sorted(t.to_pylist(), key=lambda r: (r["scenario"], r["strategy"]))

    def consolidate(self) -> tuple[Path, Path] | None:
        """results.parquet and results.csv with every finished row."""
        import pyarrow as pa
        import pyarrow.csv as pcsv
        import pyarrow.parquet as pq

        rows = self.rows()
        if not rows:
            return None
        table = pa.Table.from_pylist(_uniform(rows))
        parquet = atomic(self.out / "results.parquet", lambda tmp: pq.write_table(table, tmp))
        csv = atomic(self.out / "results.csv", lambda tmp: pcsv.write_csv(table, tmp))
        return parquet, csv


def _uniform(rows: list[dict]) -> list[dict]:
    """Rows with the same keys in a stable order (missing values None)."""
    keys = list(HEAD)
    for r in rows:
        keys += [k for k in r if k not in keys]
    return [{k: r.get(k) for k in keys} for r in rows]
