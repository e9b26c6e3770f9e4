"""The run directory: crash-safe checkpoints of a synthesis.

Layout::

    RUN_DIR/
      manifest.json        what is done: version, spec hash, settings, per-phase
                           progress and diagnostics, elapsed time, file hashes
      spec.toml            a copy of the spec (its SHA-256 is in the manifest)
      p{k}_layer{j}.npz    completed layer j of the k-th phase (scaled coordinates)
      partial-p{k}-HASH.npz  finished tasks of a step in progress, one per phase running
                           (optional; the manifest's "partial" list names them; named by
                           content, so a rewrite never changes a file the manifest names)

Every file is written complete under a temporary name, flushed, fsynced and
``os.replace``'d into place; the manifest is replaced last, so at any
instant the directory describes a consistent state (a file not named in the
manifest is ignored; a named file whose SHA-256 differs is *damage* and
refuses the resume).  ``kill -9`` can therefore strike at any moment.
"""

from __future__ import annotations

import hashlib
import io
import json
import time
from pathlib import Path

import numpy as np

from pwactl.errors import CheckpointError
from pwactl.files import atomic_write

__all__ = ["RunDirectory", "FORMAT_VERSION", "MANIFEST", "SPEC_COPY"]

#: Version of the run-directory layout (bumped on incompatible changes).
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
SPEC_COPY = "spec.toml"


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _major(version: str) -> str:
    return str(version).split(".")[0]


class RunDirectory:
    """A run directory (see the module docstring).

    Use :meth:`create` for a new run and :meth:`open` to resume one; both
    raise :class:`~pwactl.errors.CheckpointError` with a one-line reason.
    """

    def __init__(self, path):
        self.path = Path(path)
        self.manifest: dict = {}

    # -- creation and opening ---------------------------------------------------------
    @classmethod
    def create(cls, path, problem, manifest: dict) -> "RunDirectory":
        """Start a new run in ``path`` (created if missing).

        Refuses a directory that holds an unfinished run (resume it instead);
        a finished run's directory is reused (its files are overwritten).
        """
        rd = cls(path)
        mpath = rd.path / MANIFEST
        if mpath.exists():
            try:
                old = json.loads(mpath.read_text())
            except (OSError, ValueError):
                old = None
            if not isinstance(old, dict) or "format" not in old or "spec_hash" not in old:
                raise CheckpointError(f"{rd.path}: its {MANIFEST} is not a pwactl run's; give "
                                      "--run-dir a new or empty directory")
            if not old.get("finished"):
                raise CheckpointError(f"{rd.path}: holds an unfinished run; continue it with "
                                      f"`pwactl resume {rd.path}` or delete the directory")
            for f in rd.path.iterdir():
                if f.name == MANIFEST or f.suffix == ".npz":
                    f.unlink()
        elif rd.path.exists() and not rd.path.is_dir():
            raise CheckpointError(f"{rd.path}: run directory path exists and is not a directory")
        elif rd.path.is_dir() and any(not f.name.startswith(".") and not (
                f.name == SPEC_COPY and f.is_file()
                and f.read_bytes() == problem.spec_text.encode()) for f in rd.path.iterdir()):
            # (this spec's copy alone, or temporary files: a run killed before its manifest)
            # a run writes its spec copy and layer files here: never over a user's files
            raise CheckpointError(f"{rd.path}: holds files and no pwactl run; give --run-dir a "
                                  "new or empty directory")
        try:
            rd.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CheckpointError(f"{rd.path}: cannot make the run directory "
                                  f"({exc.strerror or exc})") from None
        text = problem.spec_text.encode()
        atomic_write(rd.path / SPEC_COPY, text)
        rd.manifest = dict(manifest, format=FORMAT_VERSION, spec_hash=_sha256(text),
                           files={}, created=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
        rd.write_manifest()
        return rd

    @classmethod
    def open(cls, path, current_version: str) -> "RunDirectory":
        """Open a run for resuming; validates format, version, spec hash and file hashes."""
        rd = cls(path)
        mpath = rd.path / MANIFEST
        if not mpath.is_file():
            raise CheckpointError(f"{rd.path}: not a pwactl run directory (no {MANIFEST})")
        try:
            rd.manifest = json.loads(mpath.read_text())
            if not isinstance(rd.manifest, dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError) as exc:
            raise CheckpointError(f"{mpath}: damaged checkpoint manifest ({exc})") from None
        m = rd.manifest
        for key in ("format", "pwactl_version", "spec_hash", "files", "phases", "settings"):
            if key not in m:
                raise CheckpointError(f"{mpath}: damaged checkpoint manifest (missing {key!r})")
        for key, kind in (("files", dict), ("phases", dict), ("settings", dict)):
            if not isinstance(m[key], kind):
                raise CheckpointError(f"{mpath}: damaged checkpoint manifest ({key!r} is not a "
                                      f"JSON object)")
        if m["format"] != FORMAT_VERSION:
            raise CheckpointError(f"{mpath}: run directory format {m['format']} is not supported "
                                  f"(this pwactl writes format {FORMAT_VERSION})")
        if _major(m["pwactl_version"]) != _major(current_version):
            raise CheckpointError(f"{mpath}: run was started by pwactl {m['pwactl_version']}, this "
                                  f"is {current_version} (major versions differ); start a new run")
        spath = rd.path / SPEC_COPY
        try:
            text = spath.read_bytes()
        except OSError as exc:
            raise CheckpointError(f"{spath}: spec copy missing ({exc.strerror})") from None
        if _sha256(text) != m["spec_hash"]:
            raise CheckpointError(f"{spath}: spec changed since the run started (SHA-256 "
                                  f"{_sha256(text)[:12]}..., manifest {m['spec_hash'][:12]}...); "
                                  f"start a new run with `pwactl synth`")
        source = m.get("source")
        if source and Path(source).is_file() and Path(source).resolve() != spath.resolve():
            if _sha256(Path(source).read_bytes()) != m["spec_hash"]:
                raise CheckpointError(f"{source}: spec changed since the run in {rd.path} started; "
                                      f"start a new run with `pwactl synth` (or restore the spec)")
        for name, digest in m["files"].items():
            fpath = rd.path / name
            try:
                data = fpath.read_bytes()
            except OSError:
                raise CheckpointError(f"{fpath}: checkpoint file missing") from None
            if _sha256(data) != digest:
                raise CheckpointError(f"{fpath}: damaged checkpoint file (SHA-256 mismatch)")
        return rd

    @property
    def spec_path(self) -> Path:
        return self.path / SPEC_COPY

    # -- files ------------------------------------------------------------------------
    def write_manifest(self) -> None:
        self.manifest["updated"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        data = json.dumps(self.manifest, indent=1, sort_keys=True).encode()
        atomic_write(self.path / MANIFEST, data)

    def write_arrays(self, name: str, arrays: dict) -> str:
        """Write an ``.npz`` file and record its hash (call :meth:`write_manifest` after).

        ``name`` may contain ``{digest}``, replaced by the first 16 hex digits of the
        content's SHA-256: a file that is rewritten during a run (the partial step) must
        get a new name each time, or a ``kill -9`` between its replacement and the
        manifest's would leave the manifest naming a file whose content changed.
        Returns the name written.
        """
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        data = buf.getvalue()
        digest = _sha256(data)
        name = name.format(digest=digest[:16])
        atomic_write(self.path / name, data)
        self.manifest["files"][name] = digest
        return name

    def forget(self, name: str) -> None:
        """Stop referencing a file (it is deleted after the next manifest write)."""
        self.manifest["files"].pop(name, None)

    def remove_unreferenced(self) -> None:
        for f in self.path.glob("*.npz"):
            if f.name not in self.manifest["files"]:
                try:
                    f.unlink()
                except OSError:  # pragma: no cover
                    pass

    def read_arrays(self, name: str) -> dict:
        fpath = self.path / name
        if name not in self.manifest["files"]:
            raise CheckpointError(f"{fpath}: not recorded in the manifest (damaged checkpoint)")
        try:
            with np.load(fpath, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise CheckpointError(f"{fpath}: damaged checkpoint file ({exc})") from None
