"""Output sinks of a sweep: CSV appended per chunk, or a parquet directory of part files; resume reads them."""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

from .spec import SweepSpec, column_types


class _Sink:
    def __init__(self, path: Path, spec: SweepSpec):
        self.path, self.spec = path, spec
        self.columns = spec.columns + ["spec_hash"]
        self.types = column_types(spec)

    def _refuse(self, found: str):
        raise ValueError(f"--out {str(self.path)!r} was written by a different sweep spec (hash {found}; this spec "
                         f"is {self.spec.hash}); choose another --out or remove it")

    def _existing(self, resume: bool) -> bool:
        if not self.path.exists():
            return False
        if not resume:
            raise ValueError(f"--out {str(self.path)!r} already exists; pass --resume to continue that sweep, "
                             "or choose another --out")
        return True


class CsvSink(_Sink):
    """CSV, one line per row, appended and fsynced per chunk; floats written with repr (exact)."""

    def open(self, resume: bool) -> dict[int, dict]:
        done: dict[int, dict] = {}
        if self._existing(resume) and self.path.stat().st_size:
            data = self.path.read_bytes()
            if not data.endswith(b"\n"):  # an interrupted write: drop the partial last line
                data = data[: data.rfind(b"\n") + 1]
                with open(self.path, "r+b") as fh:
                    fh.truncate(len(data))
            reader = csv.reader(io.StringIO(data.decode("utf-8"), newline=""))
            header = next(reader, None)
            if header is None:
                return done
            if "spec_hash" not in header or "row" not in header:
                raise ValueError(f"--out {str(self.path)!r} is not a wispsim sweep table (no row/spec_hash columns)")
            if header != self.columns:
                self._refuse("unknown: other columns")
            for line in reader:
                if len(line) != len(header):
                    continue
                rec = {c: _from_text(v, self.types[c]) for c, v in zip(header, line)}
                if rec["spec_hash"] != self.spec.hash:
                    self._refuse(rec["spec_hash"])
                done.setdefault(rec["row"], rec)
        if not self.path.exists() or not self.path.stat().st_size:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "w", encoding="utf-8", newline="") as fh:
                csv.writer(fh).writerow(self.columns)
        return done

    def write(self, records: list[dict]):
        buf = io.StringIO()
        w = csv.writer(buf)
        for rec in records:
            w.writerow([_to_text(rec.get(c)) for c in self.columns])
        with open(self.path, "a", encoding="utf-8", newline="") as fh:
            fh.write(buf.getvalue())
            fh.flush()
            os.fsync(fh.fileno())


def _to_text(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _from_text(v: str, kind: str):
    if kind == "int":
        return int(v)
    if kind == "float":
        return None if v == "" else float(v)
    if kind == "bool":
        return None if v == "" else v == "True"
    return v


class ParquetSink(_Sink):
    """A directory ``NAME.parquet/`` of ``part-NNNNNN.parquet`` files, one per chunk, each written to a
    hidden temporary name and renamed (atomic), plus ``_sweep.json`` (spec hash and spec). pandas and
    pyarrow read the directory as one table (``pd.read_parquet(path)``)."""

    def _schema(self):
        import pyarrow as pa

        pa_type = {"int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(), "str": pa.string(), "json": pa.string()}
        return pa.schema([(c, pa_type[self.types[c]]) for c in self.columns])

    def open(self, resume: bool) -> dict[int, dict]:
        import pyarrow.parquet as pq

        done: dict[int, dict] = {}
        meta = self.path / "_sweep.json"
        self.seq = 0
        if self._existing(resume):
            if not self.path.is_dir() or not meta.is_file():
                raise ValueError(f"--out {str(self.path)!r} exists and is not a wispsim sweep directory "
                                 "(no _sweep.json)")
            found = json.loads(meta.read_text(encoding="utf-8")).get("spec_hash")
            if found != self.spec.hash:
                self._refuse(found)
            for part in sorted(self.path.glob("part-*.parquet")):
                self.seq = max(self.seq, int(part.stem.split("-")[1]) + 1)
                for rec in pq.read_table(part).to_pylist():
                    if rec.get("spec_hash") != self.spec.hash:
                        self._refuse(rec.get("spec_hash"))
                    done.setdefault(rec["row"], rec)
        else:
            self.path.mkdir(parents=True)
            tmp = self.path / "._sweep.json.tmp"
            tmp.write_text(json.dumps({"spec_hash": self.spec.hash, "spec": self.spec.normalized()}, indent=1,
                                      allow_nan=True), encoding="utf-8")
            os.replace(tmp, meta)
        return done

    def write(self, records: list[dict]):
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist([{c: r.get(c) for c in self.columns} for r in records], schema=self._schema())
        name = f"part-{self.seq:06d}.parquet"
        self.seq += 1
        tmp = self.path / f".{name}.tmp"
        pq.write_table(table, tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, self.path / name)


def open_sink(out, spec: SweepSpec, resume: bool):
    path = Path(out)
    if path.suffix == ".csv":
        sink = CsvSink(path, spec)
    elif path.suffix == ".parquet":
        try:
            import pyarrow  # noqa: F401  (optional: the "parquet" extra; the Docker image leaves it out)
        except ImportError:
            raise ValueError(f"--out {str(path)!r}: parquet output needs pyarrow, which is not installed "
                             "(pip install 'wispsim[parquet]'); or write a .csv") from None
        sink = ParquetSink(path, spec)
    else:
        raise ValueError(f"--out {str(path)!r}: must end with .csv or .parquet")
    return sink, sink.open(resume)

