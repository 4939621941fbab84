"""batch: convert every AMC, BVH and FBX take below a folder, in parallel, incrementally,
with a report.

A BVH or FBX file holds its own skeleton. An AMC is paired with its ASF (first rule that
applies; a take none pairs is reported, never guessed):

1. the ASF of the same stem in the AMC's folder (``walk.amc`` -> ``walk.asf``);
2. the Vicon naming: ``Forrest.Jumping.AMC`` -> ``Forrest.ASF`` (the stem's part before
   its first dot, any case of extension);
3. the CMU naming: ``07_05-walk.amc`` -> the ASF whose stem is the subject number ``07``,
   alone or followed by a non-digit (``07.asf``, ``07-walk.asf``), if exactly one does;
4. the only ASF in the AMC's folder;
5. ``asf=PATH`` given by the caller.

Local runs use the standard library's process pool; ``dask_scheduler`` sends the same
function to a Dask cluster (``mocap2usd[dask]``). Outputs mirror the input tree.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..errors import ConversionError, MarkedText, UsageError, located_warning
from ..files import atomic_output, return_freed_memory, sha256, sweep_dead_temporaries
from ..options import FORMATS, ConvertOptions

__all__ = ["batch", "BatchReport", "TakeReport", "Job", "plan", "pair_asf", "run_job"]

#: The take files that hold their own skeleton, by extension (lower case).
SINGLE_FILE = ("bvh", "fbx")

_SUBJECT = re.compile(r"^(\d+)_")
#: Seconds to wait for a Dask scheduler to answer.
DASK_TIMEOUT = 10


@dataclass
class Job:
    """One take to convert; paths are absolute, ``name`` is the motion file (.amc, .bvh or
    .fbx) relative to the input. A BVH or FBX take has no ASF (``rule`` is "bvh" or
    "fbx")."""

    name: str
    amc: str
    asf: str | None
    output: str
    rule: str = ""
    #: this take's own options and root prim name, from the library's settings file
    #: (None: the batch's options, and the name convert gives it)
    options: ConvertOptions | None = None
    take_name: str | None = None

    @property
    def single(self) -> bool:
        """One file holds the whole take (BVH, FBX)."""
        return self.rule in SINGLE_FILE


@dataclass
class TakeReport:
    name: str
    status: str                    # converted, skipped, failed, unpaired, planned
    asf: str | None = None
    output: str | None = None
    frames: int = 0
    joints: int = 0
    seconds: float = 0.0
    bytes: int = 0
    warnings: list = field(default_factory=list)
    error: str | None = None


@dataclass
class BatchReport:
    input: str
    output: str
    takes: list
    seconds: float = 0.0
    jobs: int = 1
    #: the run's own warnings (the settings file's, layers made stale), not a take's
    warnings: list = field(default_factory=list)

    def count(self, status) -> int:
        return sum(1 for t in self.takes if t.status == status)

    @property
    def frames(self) -> int:
        """Frames converted in this run (skipped takes do not count)."""
        return sum(t.frames for t in self.takes if t.status == "converted")

    @property
    def ok(self) -> bool:
        return not any(t.status in ("failed", "unpaired") for t in self.takes)

    def summary(self) -> dict:
        return {"takes": len(self.takes), "converted": self.count("converted"),
                "skipped": self.count("skipped"), "failed": self.count("failed"),
                "unpaired": self.count("unpaired"), "frames": self.frames,
                "seconds": round(self.seconds, 3), "jobs": self.jobs,
                "takes_per_second": round(self.count("converted") / self.seconds, 2)
                if self.seconds else 0.0,
                "frames_per_second": round(self.frames / self.seconds, 1)
                if self.seconds else 0.0}

    def summary_line(self) -> str:
        s = self.summary()
        return (f"{s['takes']} takes: {s['converted']} converted, {s['skipped']} skipped, "
                f"{s['failed']} failed, {s['unpaired']} unpaired; {s['frames']:,} frames in "
                f"{s['seconds']:.1f} s ({s['frames_per_second']:,.0f} frames/s, "
                f"{s['takes_per_second']:.1f} takes/s, {s['jobs']} jobs)")

    def to_dict(self) -> dict:
        return {"input": self.input, "output": self.output, "summary": self.summary(),
                "warnings": [str(w) for w in self.warnings],
                "takes": [asdict(t) for t in self.takes]}


# --- pairing -----------------------------------------------------------------------------

def _by_suffix(folder: Path, suffix: str) -> list:
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() == suffix)


def pair_asf(amc: Path, fallback: Path | None = None):
    """(asf path or None, rule name) for one AMC, by the rules in the module docstring."""
    asfs = _by_suffix(amc.parent, ".asf")
    same = [a for a in asfs if a.stem == amc.stem]
    if same:
        return same[0], "same stem"
    if "." in amc.stem:            # Vicon: <Subject>.<Trial>.amc beside <Subject>.asf
        subject = amc.stem.split(".", 1)[0]
        vicon = [a for a in asfs if a.stem.lower() == subject.lower()]
        if len(vicon) == 1:
            return vicon[0], "Vicon subject"
    m = _SUBJECT.match(amc.stem)
    if m:
        subject = m.group(1)
        hits = [a for a in asfs if re.fullmatch(re.escape(subject) + r"(\D.*)?", a.stem)]
        exact = [a for a in hits if a.stem == subject]
        if len(exact) == 1:
            return exact[0], "subject number"
        if len(hits) == 1:
            return hits[0], "subject number"
    if len(asfs) == 1:
        return asfs[0], "only ASF in folder"
    if fallback is not None:
        return fallback, "--asf"
    return None, ("several ASF files in the folder, none by stem or subject (give one "
                  "with <<asf>>)" if asfs else "no ASF in the folder (give one with <<asf>>)")


def plan(input_dir, output_dir, *, asf=None, fmt: str = "usdc", settings=None,
         options: ConvertOptions | None = None) -> list:
    """Jobs for every AMC, BVH and FBX below ``input_dir`` (sorted), outputs mirroring the tree;
    ``settings`` (a :class:`~mocap2usd.read.settings.TakeSettings`) gives takes their own
    options over ``options``."""
    input_dir, output_dir = Path(input_dir), Path(output_dir)
    if not input_dir.is_dir():
        raise UsageError(f"{input_dir}: not a folder")
    ext = "." + fmt.lstrip(".")
    if ext not in FORMATS:
        raise UsageError(f"<<fmt>> must be one of {', '.join(e[1:] for e in FORMATS)}")
    fallback = Path(asf).resolve() if asf else None
    if fallback is not None and not fallback.is_file():
        raise UsageError(f"<<asf>> {asf}: no such file")
    jobs = []
    # symlinks count too, dangling or looping ones included: they are reported, not dropped
    takes = (".amc",) + tuple("." + e for e in SINGLE_FILE)
    for amc in sorted(p for p in input_dir.rglob("*") if p.suffix.lower() in takes
                      and (p.is_file() or p.is_symlink())):
        rel = amc.relative_to(input_dir)
        own, take_name = settings.for_take(rel.as_posix(), options or ConvertOptions()) \
            if settings is not None else (None, None)
        if own == (options or ConvertOptions()):
            own = None
        if amc.suffix.lower()[1:] in SINGLE_FILE:
            out = (output_dir / rel).with_suffix(ext)
            jobs.append(Job(name=rel.as_posix(), amc=str(amc.resolve()), asf=None,
                            output=str(out.resolve()), rule=amc.suffix.lower()[1:],
                            options=own,
                            take_name=take_name))
            continue
        skel, rule = pair_asf(amc, fallback)
        out = (output_dir / rel).with_suffix(ext)
        jobs.append(Job(name=rel.as_posix(), amc=str(amc.resolve()),
                        asf=str(skel.resolve()) if skel else None,
                        output=str(out.resolve()), rule=rule, options=own,
                        take_name=take_name))
    return jobs


# --- one take ------------------------------------------------------------------------------

def _provenance(path: Path):
    """(mocap2usd provenance dict, defaultPrim) of a take we wrote, or None for a file that
    is not one (or cannot be read)."""
    if not path.is_file():
        return None
    try:
        from pxr import Sdf
        layer = Sdf.Layer.OpenAsAnonymous(str(path))
        if not layer:
            return None
        data = dict(layer.customLayerData.get("mocap2usd", {}))
        return (data, layer.defaultPrim) if data.get("options") else None
    except Exception:
        return None


def up_to_date(job: Job, options: ConvertOptions) -> dict | None:
    """The provenance of ``job.output`` if it records the same sources and options (the
    job's own, from the settings file, where it has them) and name."""
    options = job.options or options
    found = _provenance(Path(job.output))
    if found is None:
        return None
    data, prim = found
    if job.take_name is not None and prim != job.take_name:
        return None
    if job.single:
        same = (data.get("options") == options.signature()
                and data.get(f"{job.rule}_sha256") == sha256(job.amc))
    else:
        same = (data.get("options") == options.signature()
                and data.get("amc_sha256") == sha256(job.amc)
                and data.get("asf_sha256") == sha256(job.asf))
    return data if same else None


def run_job(job: Job, options: ConvertOptions, force: bool = False) -> TakeReport:
    """Convert one take; never raises for a bad take (the error goes in the report)."""
    from .convert import convert
    t0 = time.perf_counter()
    if job.asf is None and not job.single:
        return TakeReport(name=job.name, status="unpaired", error=MarkedText(job.rule))
    if not Path(job.amc).is_file():
        why = "a dangling or looping symlink" if Path(job.amc).is_symlink() else "not a file"
        return TakeReport(name=job.name, status="failed", asf=job.asf, output=job.output,
                          error=f"{job.amc}: cannot read: {why}")
    try:
        done = None if force else up_to_date(job, options)
        if done is not None:
            return TakeReport(name=job.name, status="skipped", asf=job.asf, output=job.output,
                              frames=int(done.get("frames", 0)),
                              joints=int(done.get("joints", 0)),
                              bytes=Path(job.output).stat().st_size,
                              seconds=time.perf_counter() - t0)
        Path(job.output).parent.mkdir(parents=True, exist_ok=True)
        own = job.options or options
        r = convert(job.amc, None, job.output, own, force=True, name=job.take_name) \
            if job.single else convert(job.asf, job.amc, job.output, own, force=True,
                                    name=job.take_name)
        return TakeReport(name=job.name, status="converted", asf=job.asf, output=r.output,
                          frames=r.frames, joints=r.joints, seconds=time.perf_counter() - t0,
                          bytes=Path(r.output).stat().st_size, warnings=list(r.warnings))
    except KeyboardInterrupt:
        raise
    except Exception as e:              # isolate: one bad take never stops the others
        return TakeReport(name=job.name, status="failed", asf=job.asf, output=job.output,
                          seconds=time.perf_counter() - t0, error=str(e))


def _run_job_tuple(args):
    return run_job(*args)


# --- the run ---------------------------------------------------------------------------------

class _Progress:
    """A bar of takes (tqdm: takes/s, frames, time left) on a terminal, a log line per take
    otherwise; nothing when quiet."""

    def __init__(self, total, stream, quiet=False, bar=None):
        self.total, self.stream, self.quiet = total, stream, quiet
        self.tty = (hasattr(stream, "isatty") and stream.isatty()) if bar is None else bar
        self.done = self.frames = 0
        self.bar = None
        self.t0 = time.perf_counter()
        if self.tty and not quiet:
            from ..progress import bar as make_bar
            self.bar = make_bar(stream, total=total, desc="mocap2usd batch", unit=" takes",
                                leave=True)

    def update(self, rep: TakeReport):
        self.done += 1
        self.frames += rep.frames
        if self.quiet:
            return
        if self.bar is not None:
            dt = max(time.perf_counter() - self.t0, 1e-9)
            self.bar.set_postfix_str(f"{self.frames / dt:,.0f} frames/s", refresh=False)
            self.bar.update(1)
            if rep.status in ("failed", "unpaired"):
                self.bar.write(f"{rep.status}: {rep.name}: {rep.error}", file=self.stream)
        else:
            detail = f"{rep.frames} frames, {rep.seconds:.2f} s" if rep.status == "converted" \
                else (rep.error or "")
            self.stream.write(f"[{self.done}/{self.total}] {rep.status} {rep.name}"
                              f"{': ' + detail if detail else ''}\n")
            self.stream.flush()

    def close(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _sweep_temporaries(output_dir: Path):
    """Remove temporary files that dead workers left (a live concurrent run's stay)."""
    sweep_dead_temporaries(output_dir, recursive=True)


def batch(input_dir, output_dir, *, asf=None, jobs: int | None = None, fmt: str = "usdc",
          force: bool = False, dry_run: bool = False, dask_scheduler: str | None = None,
          index: str | None = None, progress=None, quiet: bool = False, show_bar=None,
          settings=None, update: bool = False,
          options: ConvertOptions | None = None, **overrides) -> BatchReport:
    """Convert every AMC, BVH and FBX below ``input_dir`` into ``output_dir`` (see the module
    docstring).

    ``options`` (a :class:`~mocap2usd.options.ConvertOptions`) or its fields as keywords
    (fps, units, meters_per_unit, missing, proxy) apply to every take; ``settings``, a
    settings file (:mod:`mocap2usd.read.settings`; default ``input_dir/takes.toml`` when
    there is one, False for none), gives folders and takes their own. An existing output
    that a conversion would replace although its sources did not change (its options did,
    or it is not a take mocap2usd wrote) is refused, naming the layers over it that would
    go stale, unless ``update`` (replace those) or ``force`` (reconvert every take). Writes
    ``report.json`` and ``report.md`` in ``output_dir`` (not on a dry run) and, with
    ``index``, a layer with a ``take`` variant per converted take. Progress goes to
    ``progress`` (a stream, default stderr): a bar when ``show_bar`` (default: when the
    stream is a terminal), else a line per take; nothing when ``quiet``.
    """
    t0 = time.perf_counter()
    options = ConvertOptions.make(options, **overrides)
    output_dir = Path(output_dir)
    take_settings = _settings(input_dir, settings)
    job_list = plan(input_dir, output_dir, asf=asf, fmt=fmt, settings=take_settings,
                    options=options)
    notes = [] if take_settings is None else [
        located_warning(take_settings.path, line, f"[{table}] names no take or folder below "
                                                  f"{input_dir}")
        for table, line in take_settings.unused()]
    n_jobs = jobs or os.cpu_count() or 1
    if n_jobs < 1:
        raise UsageError(f"<<jobs>> must be at least 1, not {n_jobs}")
    stream = progress if progress is not None else sys.stderr
    if dry_run:
        paired = [bool(j.asf or j.single) for j in job_list]
        reps = [TakeReport(name=j.name, status="planned" if ok else "unpaired", asf=j.asf,
                           output=j.output, error=None if ok else MarkedText(j.rule))
                for j, ok in zip(job_list, paired)]
        return BatchReport(input=str(input_dir), output=str(output_dir), takes=reps,
                           seconds=time.perf_counter() - t0, jobs=n_jobs, warnings=notes)
    _check_writable(output_dir, index)
    if not force:
        notes += _check_replacing(job_list, options, output_dir, update)
    bar = _Progress(len(job_list), stream, quiet=quiet, bar=show_bar)
    results = {}
    work = [(j, options, force) for j in job_list]
    try:
        if dask_scheduler:
            _run_dask(dask_scheduler, work, results, bar)
        elif n_jobs == 1:
            for w in work:
                rep = run_job(*w)
                results[rep.name] = rep
                bar.update(rep)
        else:
            _run_pool(n_jobs, work, results, bar)
    finally:
        bar.close()
        _sweep_temporaries(output_dir)
    reps = [results[j.name] for j in job_list]
    report = BatchReport(input=str(input_dir), output=str(output_dir), takes=reps,
                         seconds=time.perf_counter() - t0,
                         jobs=1 if dask_scheduler is None and n_jobs == 1 else n_jobs,
                         warnings=notes)
    write_reports(report, output_dir)
    if index:
        write_index(report, Path(index), fps=options.fps)
    return report


def _settings(input_dir, settings):
    """The library's settings (None without a file): ``settings`` a path, None for
    ``input_dir/takes.toml`` when there is one, False for none."""
    from ..read.settings import SETTINGS_NAME, read_settings
    if settings is False:
        return None
    if settings is None:
        found = Path(input_dir) / SETTINGS_NAME
        return read_settings(found) if found.is_file() else None
    path = Path(settings)
    if not path.is_file():
        raise UsageError(f"<<settings>> {settings}: no such file")
    return read_settings(path)


#: Outputs named one by one in a refusal to replace them (the rest are counted).
LISTED = 5


def _check_replacing(job_list, options, output_dir: Path, update: bool) -> list:
    """Refuse (UsageError) to replace outputs whose sources are unchanged: ones whose
    recorded options differ from this run's, and files mocap2usd did not write; with
    ``update``, warnings naming them and the layers they make stale instead."""
    replacing = []
    for job in job_list:
        out = Path(job.output)
        if not (job.asf or job.single) or not out.exists():
            continue
        found = _provenance(out)
        if found is None:
            replacing.append((job, "it is not a take mocap2usd wrote"))
            continue
        data, prim = found
        want = job.options or options
        if data.get("options") != want.signature():
            was, now = json.loads(data["options"]), json.loads(want.signature())
            changed = ", ".join(f"{k.replace('_', '-')} {_shown(was.get(k))} -> "
                                f"{_shown(now[k])}" for k in sorted(now) if was.get(k) != now[k])
            replacing.append((job, f"its options changed: {changed}"))
        elif job.take_name is not None and prim != job.take_name:
            replacing.append((job, f"its name changed: {prim} -> {job.take_name}"))
    if not replacing:
        return []
    stale = layers_over({Path(j.output).resolve() for j, _ in replacing}, output_dir)
    lines = [f"{j.output}: {why}" for j, why in replacing[:LISTED]]
    if len(replacing) > LISTED:
        lines.append(f"and {len(replacing) - LISTED} more")
    over = [f"{layer} (over {Path(src).name})" for layer, src, _kind in stale[:LISTED]]
    if len(stale) > LISTED:
        over.append(f"and {len(stale) - LISTED} more")
    if not update:
        raise UsageError(
            f"{len(replacing)} output{'s' if len(replacing) != 1 else ''} would be replaced "
            f"although {'their' if len(replacing) != 1 else 'its'} sources did not "
            f"change:\n  " + "\n  ".join(lines) +
            ("\nlayers over them would go stale:\n  " + "\n  ".join(over) if over else "") +
            "\nuse <<update>> to replace them (or <<force>> to reconvert every take)")
    return [MarkedText(f"{line} (replaced by <<update>>)") for line in lines] + \
        [MarkedText(f"{layer} (over {Path(src).name}): now stale; remake it with "
                    f"'mocap2usd {kind} --refresh {layer}'") for layer, src, kind in stale]


def _shown(value) -> str:
    return "default" if value is None else repr(value)


def layers_over(outputs: set, folder: Path) -> list:
    """[(layer, source, kind)] of the mocap2usd layers below ``folder`` (retime, edit, retarget)
    whose recorded source or take is one of ``outputs`` (resolved paths)."""
    from pxr import Sdf
    from ..usd.layering import LAYER_KINDS
    found = []
    for path in sorted(folder.rglob("*")):
        if path.suffix.lower() not in (".usda", ".usdc", ".usd") or path.resolve() in outputs \
                or not path.is_file():
            continue
        try:
            layer = Sdf.Layer.OpenAsAnonymous(str(path))
            data = dict(layer.customLayerData.get("mocap2usd", {})) if layer else {}
        except Exception:
            continue
        for kind in LAYER_KINDS:
            record = data.get(kind)
            if not isinstance(record, dict):
                continue
            deps = [record.get("source")] + [d.get("path") for d in dict(
                record.get("inputs") or {}).values() if isinstance(d, dict)]
            for dep in deps:
                if dep and (path.parent / dep).resolve() in outputs:
                    found.append((str(path), str((path.parent / dep).resolve()), kind))
                    break
    return found


def _check_writable(output_dir: Path, index) -> None:
    """ConversionError, before any take is converted, when the output folder cannot be made
    or written, or the index cannot be written where it was asked for."""
    try:
        output_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConversionError(f"{output_dir}: cannot write there: {e.strerror}") from None
    if not output_dir.is_dir():
        raise ConversionError(f"{output_dir}: cannot write there: not a folder")
    if not os.access(output_dir, os.W_OK | os.X_OK):
        raise ConversionError(f"{output_dir}: cannot write there: permission denied")
    if index:
        index = Path(index)
        if index.is_dir():
            raise ConversionError(f"{index}: cannot write the index: it is a folder")
        parent = index.parent
        if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
            why = "no such folder" if not parent.is_dir() else "permission denied"
            raise ConversionError(f"{index}: cannot write the index there: {why}")


def _worker_init(main_pid: int):
    """In each worker: end with the batch's main process, cleaning up on the way.

    A pool worker's parent is the forkserver, which lives as long as any worker does, so
    the worker watches the main process itself (a pidfd where the system has one, else a
    poll) and sends itself SIGTERM when it is gone; SIGTERM unwinds like an exception, so
    the take being written loses its temporary file."""
    return_freed_memory()
    import signal
    import threading

    def terminate(signum, frame):
        # unwind now (atomic writes remove their temporary file), and make sure the
        # process really ends: multiprocessing's exit handlers can wait forever on queues
        # whose other end is gone
        timer = threading.Timer(5.0, os._exit, args=(128 + signum,))
        timer.daemon = True
        timer.start()
        raise SystemExit(128 + signum)
    signal.signal(signal.SIGTERM, terminate)
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the main process handles Ctrl-C

    def watch():
        try:
            import select
            fd = os.pidfd_open(main_pid)
            select.select([fd], [], [])           # readable once the process has exited
        except (AttributeError, OSError):
            while True:
                try:
                    os.kill(main_pid, 0)
                except ProcessLookupError:
                    break
                except PermissionError:
                    pass
                time.sleep(0.5)
        os.kill(os.getpid(), signal.SIGTERM)
    threading.Thread(target=watch, name="mocap2usd-main-watch", daemon=True).start()


def _hide_main_script():
    """Keep pool workers from importing the caller's main script again.

    Workers started by multiprocessing import ``__main__`` by its file, which runs a script's
    top-level code again, ``batch()`` call included, unless the script guards it with
    ``if __name__ == "__main__":``. The workers only need mocap2usd, so while the pool runs
    the main module's file name is hidden from them (a module run with ``-m`` is imported by
    name, whose ``__main__`` guard holds). Returns the function that puts it back."""
    main = sys.modules.get("__main__")
    if main is None or getattr(main, "__spec__", None) is not None or \
            not hasattr(main, "__file__"):
        return lambda: None
    path = main.__file__
    del main.__file__

    def restore():
        main.__file__ = path
    return restore


_MAIN_GUARD = ("a worker process died before it could report (killed, or out of memory?); "
               "the takes it held are not written. Run again (finished takes are "
               "skipped), or use <<jobs=1>> to see the take that fails")


def _run_pool(n_jobs, work, results, bar):
    import multiprocessing as mp
    from concurrent.futures.process import BrokenProcessPool
    # forkserver: workers start from a clean process (no USD state forked from this one)
    ctx = mp.get_context("forkserver" if sys.platform != "win32" else "spawn")
    if sys.platform != "win32":
        ctx.set_forkserver_preload(["mocap2usd.commands.convert"])
    pool = ProcessPoolExecutor(max_workers=n_jobs, mp_context=ctx, initializer=_worker_init,
                               initargs=(os.getpid(),))
    graceful = True
    hidden = _hide_main_script()
    try:
        futures = {pool.submit(run_job, *w): w[0] for w in work}
        for fut in as_completed(futures):
            rep = fut.result()
            results[rep.name] = rep
            bar.update(rep)
    except BrokenProcessPool:
        raise ConversionError(_MAIN_GUARD) from None
    except KeyboardInterrupt:
        # Ctrl-C: stop handing out takes; running ones finish (whole files or none)
        raise
    except BaseException:
        # SIGTERM (SystemExit) or an error: stop the workers now; each removes its own
        # temporary file as it goes, and the sweep after the run takes the rest
        graceful = False
        for proc in list(getattr(pool, "_processes", {}).values()):
            with contextlib.suppress(Exception):
                proc.terminate()
        raise
    finally:
        pool.shutdown(wait=graceful, cancel_futures=True)
        hidden()


def _run_dask(address, work, results, bar):
    try:
        from dask.distributed import Client, as_completed as dask_completed
    except ImportError:
        raise UsageError("<<dask_scheduler>> needs Dask: pip install 'mocap2usd[dask]'") \
            from None
    if not isinstance(address, str) or "://" not in address and ":" not in address:
        raise UsageError(f"<<dask_scheduler>> {address!r} is not a scheduler address like "
                         f"tcp://host:8786")
    try:
        client = Client(address, timeout=DASK_TIMEOUT)
    except (ValueError, TypeError) as e:
        raise UsageError(f"<<dask_scheduler>> {address!r} is not a scheduler address like "
                         f"tcp://host:8786 ({e})") from None
    except (OSError, TimeoutError) as e:
        raise ConversionError(f"cannot reach the Dask scheduler at {address} within "
                              f"{DASK_TIMEOUT} s ({type(e).__name__}: {e})") from None
    with client:
        futures = client.map(_run_job_tuple, work, pure=False)
        for fut in dask_completed(futures):
            rep = fut.result()
            results[rep.name] = rep
            bar.update(rep)


# --- outputs -----------------------------------------------------------------------------

def write_reports(report: BatchReport, output_dir: Path):
    """``report.json`` and ``report.md`` in ``output_dir`` (each written atomically)."""
    with atomic_output(output_dir / "report.json") as tmp:
        tmp.write_text(json.dumps(report.to_dict(), indent=2))
    rows = ["| take | status | frames | joints | seconds | output size | warnings | error |",
            "| --- | --- | ---: | ---: | ---: | ---: | ---: | --- |"]
    for t in report.takes:
        err = (t.error or "").replace("|", "\\|").replace("\n", " ")
        rows.append(f"| {t.name} | {t.status} | {t.frames} | {t.joints} | {t.seconds:.2f} | "
                    f"{t.bytes:,} | {len(t.warnings)} | {err} |")
    text = f"# mocap2usd batch report\n\n{report.summary_line()}\n\n" + "\n".join(rows) + "\n"
    with atomic_output(output_dir / "report.md") as tmp:
        tmp.write_text(text)


def write_index(report: BatchReport, index: Path, fps: float):
    """One layer with a ``take`` variant set on ``/Library``: one variant per take."""
    from pxr import Sdf, Usd, UsdGeom
    from ..usd.author import write_stage_metadata
    from ..motion.joints import make_identifier
    takes = [t for t in report.takes if t.status in ("converted", "skipped") and t.output]
    if not takes:
        return
    names, used = [], set()
    for t in takes:
        n = make_identifier(Path(t.name).with_suffix("").as_posix(), prefix="take_")
        base, k = n, 1
        while n in used:
            k += 1
            n = f"{base}_{k}"
        used.add(n)
        names.append(n)
    starts, ends, mpus, rates = [], [], [], []
    for t in takes:
        layer = Sdf.Layer.OpenAsAnonymous(t.output)
        starts.append(layer.startTimeCode)
        ends.append(layer.endTimeCode)
        mpus.append(layer.pseudoRoot.GetInfo(UsdGeom.Tokens.metersPerUnit))
        rates.append(layer.timeCodesPerSecond)
    with atomic_output(index) as tmp:
        layer = Sdf.Layer.CreateNew(str(tmp))
        # takes at another rate play right in seconds: USD rescales their time codes
        common = max(set(rates), key=rates.count)
        write_stage_metadata(layer, default_prim="Library", fps=fps or common,
                             start=min(starts),
                             end=max(ends), meters_per_unit=mpus[0])
        stage = Usd.Stage.Open(layer)
        prim = stage.DefinePrim("/Library")
        vset = prim.GetVariantSets().AddVariantSet("take")
        for name, t in zip(names, takes):
            vset.AddVariant(name)
            vset.SetVariantSelection(name)
            with vset.GetVariantEditContext():
                rel = os.path.relpath(t.output, index.parent.resolve()).replace(os.sep, "/")
                prim.GetReferences().AddReference(rel if rel.startswith("../") else "./" + rel)
        vset.SetVariantSelection(names[0])
        layer.Save()
