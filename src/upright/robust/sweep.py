"""Running a study's samples in chunks — in this process, or on a Dask cluster — with every
chunk's rows written to Parquet as it arrives, so a killed sweep resumes where it stopped.

``OUT/parts/START-STOP.parquet`` holds samples START … STOP − 1, written to a temporary name
and renamed (a part is whole or absent); ``OUT/study.json`` names the study the parts belong
to. When every chunk is in, ``OUT/samples.parquet`` is their rows in index order. Whether the
chunks ran here or on any number of workers in any order, the file is the same, byte for byte:
a sample depends on the study's seed and its index only.

Dask (``pip install 'upright[cluster]'``) is imported only when ``workers`` or ``scheduler`` is
given: ``workers = N`` starts a :class:`distributed.LocalCluster` of N single-threaded worker
processes; ``scheduler`` connects to a running cluster (``dask scheduler`` and ``dask worker``
on the machines, each with upright installed).
"""

from __future__ import annotations

import importlib
import json
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from upright.errors import ConfigError
from upright.robust.monte_carlo import COLUMNS, Study, sample_rows

__all__ = ["chunks", "read_samples", "run_chunk", "sweep"]

Progress = Callable[[int], None]


def chunks(study: Study) -> list[tuple[int, int]]:
    """The study's (start, stop) index ranges."""
    n, size = study.settings.samples, study.settings.chunk
    return [(start, min(start + size, n)) for start in range(0, n, size)]


def _columns(study: Study) -> list[str]:
    return ["index", *(p.key for p in study.parameters), *COLUMNS[1:]]


def run_chunk(study: Study, start: int, stop: int, threads: int | None = 1) -> Any:
    """Samples start … stop − 1 as a pyarrow Table (what a Dask worker runs, on one thread),
    on ``threads`` threads (None: the default; :func:`~upright.robust.monte_carlo.on_threads`):
    the rows are the same in the same order whatever the number."""
    import pyarrow as pa

    rows = sample_rows(study, start, stop, threads)
    names = _columns(study)
    arrays = {name: [row[name] for row in rows] for name in names}
    types = {"index": pa.int64(), "survived": pa.bool_(), "status": pa.string(),
             "run_seed": pa.int64()}
    return pa.table({name: pa.array(arrays[name], type=types.get(name, pa.float64()))
                     for name in names},
                    metadata={"upright.study": study.key})


def _parquet() -> Any:
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise ConfigError("upright robust writes its samples with pyarrow: pip install "
                          "'upright[cluster]' (or pyarrow)") from None
    return pq


def _write(table: Any, path: Path) -> None:
    """Write ``table`` whole or not at all: to a temporary name, synced to the disk, renamed,
    and the folder's entry synced (a crash leaves the old part, or the new one, never half)."""
    pq = _parquet()
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, temporary)
    with open(temporary, "rb") as handle:
        os.fsync(handle.fileno())
    os.replace(temporary, path)
    folder = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(folder)
    finally:
        os.close(folder)


def _manifest(study: Study, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "parts").mkdir(exist_ok=True)
    manifest = out / "study.json"
    mine = {"study": study.key, "source": study.source, "seed": study.settings.seed,
            "chunk": study.settings.chunk}
    if manifest.exists():
        try:
            theirs = json.loads(manifest.read_text())
        except (OSError, ValueError):
            theirs = {}
        if theirs.get("study") != study.key:
            raise ConfigError(f"--out {out}: it holds the samples of another study "
                              f"({theirs.get('source', '?')}, seed {theirs.get('seed', '?')}, "
                              "chunk {}); choose another --out, or delete it".format(
                                  theirs.get("chunk", "?")))
        return
    temporary = manifest.with_name(".study.json.tmp")
    temporary.write_text(json.dumps(mine, indent=1) + "\n")
    os.replace(temporary, manifest)


def _done(out: Path, study: Study | None = None) -> set[tuple[int, int]]:
    """The chunks whose parts are in ``out``; with ``study``, only those whose part reads back
    whole — its footer, its row count, this study's key — the others (truncated, empty, of a
    sweep killed mid-write before parts were synced) are removed and run again."""
    found = set()
    for path in (out / "parts").glob("*.parquet"):
        start, _, stop = path.stem.partition("-")
        if not (start.isdigit() and stop.isdigit()):
            continue
        if study is not None and not _whole(path, study, int(stop) - int(start)):
            path.unlink(missing_ok=True)
            continue
        found.add((int(start), int(stop)))
    return found


def _whole(path: Path, study: Study, rows: int) -> bool:
    """Whether the part at ``path`` reads back as ``rows`` rows of ``study``."""
    pq = _parquet()
    try:
        meta = pq.read_metadata(path)
        key = (pq.read_schema(path).metadata or {}).get(b"upright.study")
    except Exception:  # a damaged file: whatever pyarrow raises for it, it is not whole
        return False
    return bool(meta.num_rows == rows and key == study.key.encode())


def _part(out: Path, start: int, stop: int) -> Path:
    return out / "parts" / f"{start:010d}-{stop:010d}.parquet"


def _distributed() -> Any:
    """Dask's distributed (untyped: Any), or a one-line error naming the extra."""
    try:
        return importlib.import_module("distributed")
    except ImportError:
        raise ConfigError("--workers and --scheduler run on Dask: pip install "
                          "'upright[cluster]' (or dask[distributed])") from None


@contextmanager
def _client(workers: int | None, scheduler: str | None) -> Iterator[Any]:
    distributed = _distributed()
    if scheduler is not None:
        try:
            client = distributed.Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as error:
            raise ConfigError(f"--scheduler {scheduler}: cannot connect: {error}") from None
        except (ValueError, TypeError) as error:  # distributed's parse of the address
            raise ConfigError(f"--scheduler {scheduler}: not a scheduler's address (expected "
                              f"tcp://host:port; {' '.join(str(error).split())})") from None
        try:
            yield client
        finally:
            client.close()
        return
    # its HTTP server on a free port: with none given it takes 8787, and a second cluster on the
    # machine (a user's Dask, another sweep) makes it warn and move
    cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       dashboard_address=":0", silence_logs=50)
    client = distributed.Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def sweep(study: Study, out: str | Path, *, workers: int | None = None,
          scheduler: str | None = None, progress: Progress | None = None,
          threads: int | None = None) -> Path:
    """Run every chunk not yet in ``out`` and write ``out/samples.parquet``; returns its path.
    ``progress(n)`` is called with the samples each chunk adds (those found done included);
    without workers or a scheduler, a chunk runs on ``threads`` threads (None: the default,
    :func:`~upright.robust.monte_carlo.default_threads`; :func:`run_chunk`)."""
    out = Path(out)
    _parquet()  # a missing extra is named before anything is made (it left a half-made folder)
    if workers is not None or scheduler is not None:
        _distributed()
    _manifest(study, out)
    done = _done(out, study)
    todo = [c for c in chunks(study) if c not in done]
    if progress is not None:
        progress(study.settings.samples - sum(stop - start for start, stop in todo))
    if todo and workers is None and scheduler is None:
        for start, stop in todo:
            _write(run_chunk(study, start, stop, threads), _part(out, start, stop))
            if progress is not None:
                progress(stop - start)
    elif todo:
        as_completed = _distributed().as_completed

        with _client(workers, scheduler) as client:
            [shared] = client.scatter([study], broadcast=True)
            futures = {client.submit(run_chunk, shared, start, stop, pure=False): (start, stop)
                       for start, stop in todo}
            try:
                for future in as_completed(futures):
                    start, stop = futures[future]
                    _write(future.result(), _part(out, start, stop))
                    if progress is not None:
                        progress(stop - start)
            except BaseException:
                client.cancel(list(futures))
                raise
    return _gather(study, out)


def _gather(study: Study, out: Path) -> Path:
    import pyarrow as pa

    pq = _parquet()
    tables = []
    for start, stop in chunks(study):
        table = pq.read_table(_part(out, start, stop))
        if (table.schema.metadata or {}).get(b"upright.study") != study.key.encode():
            raise ConfigError(f"{_part(out, start, stop)}: a part of another study; delete "
                              f"{out} or choose another --out")
        tables.append(table)
    whole = pa.concat_tables(tables).replace_schema_metadata({"upright.study": study.key})
    target = out / "samples.parquet"
    _write(whole, target)
    return target


def read_samples(path: str | Path) -> dict[str, Any]:
    """A samples file's columns as numpy arrays."""
    pq = _parquet()
    table = pq.read_table(path)
    return {name: table.column(name).to_numpy(zero_copy_only=False)
            for name in table.column_names}


def rich_progress(total: int, *, enabled: bool | None = None, label: str = "samples"
                  ) -> tuple[Any, Progress]:
    """A rich progress bar on stderr (shown on a terminal unless ``enabled`` says), and the
    callback that advances it."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    console = Console(file=sys.stderr)
    show = console.is_terminal if enabled is None else enabled
    bar = Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(),
                   TimeElapsedColumn(), TimeRemainingColumn(), console=console,
                   disable=not show, transient=False)
    task = bar.add_task("samples", total=total)

    def advance(n: int) -> None:
        bar.update(task, advance=n)

    return bar, advance
