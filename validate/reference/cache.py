"""The reference cache: Mitsuba reference passes stored on disk, keyed by their content.

``ReferenceCache`` is a ``validate.reference.sources.ReferenceSource``. An entry's key is the SHA-256 of a
canonical JSON document (``CacheKey.material``) holding everything that affects the pass:

- the resolved scene: every field of the frozen ``Scene`` records except those that only
  describe or judge it (``name``, ``description``, ``tags``, ``expect``, the file's name and text,
  and the records' ``key`` paths); fields added later are included automatically;
- the bytes of every asset the scene names (textures, meshes, environments), by SHA-256;
- the pass (name, kind, light, model pass) and the requested spp override;
- the Mitsuba and drjit versions, the variant, its LLVM version and the LLVM target the
  kernels are compiled for (``validate.reference.mitsuba.targets``);
- the source of the modules that build the reference (``REFERENCE_CODE``: the Mitsuba adapter
  package and the scene package), so that a change to the adapter or the shapes cannot be served a
  stale image.
Changing any of them selects another entry (a re-render); nothing else does.

Location: ``--cache-dir``, else ``$VALIDATE_CACHE_DIR``, else the user's cache directory
(platformdirs), with entries under ``references/``. Tests and benchmarks pass a fresh folder.

Safety:
- writes go to a temporary file in the entry's folder, are fsync'ed and renamed over the entry,
  so a reader sees the old entry or the new one, never a partial one; a killed writer leaves at
  most a temporary file, removed by the next writer of that key;
- one render per key at a time: the writer holds ``<entry>.lock`` (``filelock``, an OS lock that
  dies with its process), and re-checks for the entry after acquiring it, so two processes
  asking for the same reference (pytest-xdist, two runs) render it once and both read it;
- every entry carries a SHA-256 of its contents and its own key: a corrupt, truncated or
  misplaced entry is detected, reported (``messages``, and the ``validate.reference.cache`` logger) and
  re-rendered.

Shared launches (``validate.reference.shared_launch``): the first miss of a deterministic pass
renders all of the scene's missing deterministic passes in one Mitsuba launch; each still has
its own entry and key.

Entry layout: MAGIC | SHA-256 of the rest (32 bytes) | header length (uint32 LE) | header JSON |
payload (``numpy.savez``: rgb, and variance / noise_sample for stochastic passes).

Timed passes (``get_timed``): a sweep that measures the reference's own cost (the
ambient-occlusion convergence sweep) times the pass once, when it renders it, and stores the
measurement in the entry's header (``timing``: ``median_s``, ``times_s``, ``measured``); a warm
run reads image and timing back and renders nothing. ``retime=True`` (``validate run
--retime``) measures again and rewrites the entry. An entry written by ``get`` has no timing: the
first timed request renders and times the pass once and adds it.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.util
import io
import json
import logging
import os
import struct
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from validate.devices import package_versions
from validate.errors import ValidateError
from validate.reference.mitsuba.adapter import ReferenceImage, batchable
from validate.reference.shared_launch import render_shared
from validate.scene.model import Scene
from validate.scene.passes import PassSpec

log = logging.getLogger(__name__)

ENV_VAR = "VALIDATE_CACHE_DIR"
APP_NAME = "rt-shading-validate"
KEY_FORMAT = 1  # bump when the key material or the entry layout changes meaning
MAGIC = b"RTVREF01"
ENTRY_SUFFIX = ".ref"

# Modules whose source decides what a reference pass looks like, by importable name: a package
# stands for every module under it (found when the key is computed, so new ones count too).
# tests/test_cache.py checks that every module of validate the adapter imports is covered.
REFERENCE_CODE = (
    "validate.reference.mitsuba",  # the adapter, its plugins, variants, moments, textures
    "validate.scene",  # the model, the pass and light registries, shapes, assets, environments
)
# Modules the adapter imports that cannot change an image (exception types, provenance).
NOT_REFERENCE_CODE = ("validate.errors", "validate.devices",
                      "validate.scene.classes")  # (classes: how a scene is judged)

# Scene fields that describe or judge a scene but do not change any pass.
_NOT_RENDERED = {
    "Scene": {"file", "path", "name", "description", "tags", "expect", "source_text"},
}


class CacheError(ValidateError):
    """The cache folder cannot be used (not writable, not a folder)."""


def cache_root(cache_dir: str | os.PathLike[str] | None = None) -> Path:
    """The cache's root folder: ``cache_dir``, else $VALIDATE_CACHE_DIR, else the user's."""
    if cache_dir:
        return Path(cache_dir).expanduser()
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env).expanduser()
    from platformdirs import user_cache_dir

    return Path(user_cache_dir(APP_NAME))


# -- the key -----------------------------------------------------------------------------
_asset_digests: dict[tuple[str, int, int, int], str] = {}


RACY_S = 2.0  # a file modified this recently may change again within its mtime's granularity


def file_digest(path: Path) -> str:
    """SHA-256 of a file's bytes, memoised per (path, inode, size, mtime) - but, as git does
    for its index, never for a file modified within RACY_S, whose time stamp cannot tell two
    quick edits of the same size apart."""
    st = path.stat()
    memo = (str(path.resolve()), st.st_ino, st.st_size, st.st_mtime_ns)
    digest = _asset_digests.get(memo)
    if digest is None:
        h = hashlib.sha256()
        with path.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        digest = h.hexdigest()
        if time.time() - st.st_mtime > RACY_S:
            _asset_digests[memo] = digest
    return digest


def canonical(value: Any) -> Any:
    """JSON-ready form of a scene record: assets by content, the non-rendering fields left out."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        skip = _NOT_RENDERED.get(type(value).__name__, set()) | {"key"}
        return {"__record__": type(value).__name__,
                **{f.name: canonical(getattr(value, f.name))
                   for f in dataclasses.fields(value) if f.name not in skip}}
    if isinstance(value, Path):
        return {"asset_sha256": file_digest(value), "suffix": value.suffix.lower()}
    if isinstance(value, dict):
        return {str(k): canonical(v) for k, v in sorted(value.items())}
    if isinstance(value, list | tuple):
        return [canonical(v) for v in value]
    if isinstance(value, bool | int | str) or value is None:
        return value
    if isinstance(value, float):
        return float.hex(value)  # exact, and JSON has no NaN
    if isinstance(value, np.generic):
        return canonical(value.item())
    raise TypeError(f"cannot key a {type(value).__name__} scene value: {value!r}")


def module_files(name: str) -> list[Path]:
    """The source files of module or package ``name`` (a package: every module under it)."""
    spec = importlib.util.find_spec(name)
    if spec is None or spec.origin is None:
        raise ValidateError(f"reference code module {name!r} is not importable")
    if spec.submodule_search_locations:
        return sorted(p for folder in spec.submodule_search_locations
                      for p in Path(folder).rglob("*.py"))
    return [Path(spec.origin)]


def reference_code_files() -> list[tuple[str, Path]]:
    """(name relative to the validate package, path) of every module in REFERENCE_CODE."""
    root = Path(resources.files("validate"))  # type: ignore[arg-type]
    return [(path.relative_to(root).as_posix(), path)
            for name in REFERENCE_CODE for path in module_files(name)]


_code_digests: dict[tuple[tuple[str, int, int, int], ...], str] = {}


def reference_code_digest() -> str:
    """SHA-256 of REFERENCE_CODE's sources (names and bytes), memoised per the files' (name,
    inode, size, mtime), and, as ``file_digest``, never while a file is within RACY_S of its
    last change: a key costs a stat of each file, not a read."""
    files = reference_code_files()
    stats = [(rel, path.stat()) for rel, path in files]
    memo = tuple((rel, st.st_ino, st.st_size, st.st_mtime_ns) for rel, st in stats)
    digest = _code_digests.get(memo)
    if digest is not None:
        return digest
    h = hashlib.sha256()
    for rel, path in files:
        h.update(rel.encode() + b"\0")
        h.update(path.read_bytes())
    digest = h.hexdigest()
    now = time.time()
    if all(now - st.st_mtime > RACY_S for _, st in stats):
        _code_digests[memo] = digest
    return digest


@functools.cache
def _installed_versions() -> tuple[tuple[str, str], ...]:
    return tuple(package_versions(("mitsuba", "drjit"), with_python=False).items())


def _package_versions() -> dict[str, str]:  # read once: a process runs what it imported
    return dict(_installed_versions())


@dataclass(frozen=True)
class CacheKey:
    digest: str  # hex SHA-256 of the canonical JSON of ``material``
    material: dict[str, Any]


def make_key(scene: Scene, spec: PassSpec, spp: int | None, variant: str,
             llvm_version: str, target: str = "") -> CacheKey:
    material = {
        "format": KEY_FORMAT,
        "scene": canonical(scene),
        "pass": dataclasses.asdict(spec),
        "spp": spp,
        "variant": variant,
        "llvm": llvm_version,
        "target": target,  # the LLVM target the kernels were compiled for (targets.py)
        "versions": _package_versions(),
        "code": reference_code_digest(),
    }
    text = json.dumps(material, sort_keys=True, separators=(",", ":"))
    return CacheKey(hashlib.sha256(text.encode()).hexdigest(), material)


# -- entries -----------------------------------------------------------------------------
class CorruptEntry(Exception):
    """An entry exists but fails its checks (internal: the cache re-renders it)."""


def encode_entry(key: CacheKey, ref: ReferenceImage,
                 timing: dict[str, Any] | None = None) -> bytes:
    arrays = {"rgb": ref.rgb}
    if ref.variance is not None:
        arrays["variance"] = ref.variance
    if ref.noise_sample is not None:
        arrays["noise_sample"] = ref.noise_sample
    buf = io.BytesIO()
    np.savez(buf, **{k: np.ascontiguousarray(v, np.float32)  # type: ignore[arg-type]
                     for k, v in arrays.items()})
    payload = buf.getvalue()
    header = json.dumps({
        "key": key.digest,
        "material": key.material,
        "created": time.time(),
        "time_s": ref.time_s,
        "spp": ref.spp,
        "seed": ref.seed,
        "stochastic": ref.stochastic,
        "meta": ref.meta,
        "payload_bytes": len(payload),
        **({"timing": timing} if timing is not None else {}),
    }, sort_keys=True, default=str).encode()
    body = struct.pack("<I", len(header)) + header + payload
    return MAGIC + hashlib.sha256(body).digest() + body


def decode_entry(data: bytes, expected_key: str | None = None) -> tuple[dict[str, Any],
                                                                          ReferenceImage]:
    """(header, image) of an entry; ``CorruptEntry`` naming what is wrong."""
    head = len(MAGIC) + 32 + 4
    if len(data) < head:
        raise CorruptEntry(f"truncated ({len(data)} bytes)")
    if data[:len(MAGIC)] != MAGIC:
        raise CorruptEntry("not a reference cache entry (bad magic)")
    stored = data[len(MAGIC):len(MAGIC) + 32]
    body = data[len(MAGIC) + 32:]
    if hashlib.sha256(body).digest() != stored:
        raise CorruptEntry("checksum mismatch (truncated or corrupt)")
    (n,) = struct.unpack("<I", body[:4])
    try:
        header = json.loads(body[4:4 + n])
        arrays = np.load(io.BytesIO(body[4 + n:]), allow_pickle=False)
        rgb = arrays["rgb"]
        variance = arrays["variance"] if "variance" in arrays.files else None
        noise_sample = arrays["noise_sample"] if "noise_sample" in arrays.files else None
    except (ValueError, KeyError, OSError) as err:
        raise CorruptEntry(f"unreadable contents ({err})") from None
    if expected_key is not None and header.get("key") != expected_key:
        raise CorruptEntry(f"holds key {header.get('key')!r}, expected {expected_key!r}")
    meta = dict(header.get("meta") or {})
    ref = ReferenceImage(rgb=rgb, variance=variance, noise_sample=noise_sample,
                         time_s=float(header["time_s"]), spp=int(header["spp"]),
                         seed=int(header["seed"]), stochastic=bool(header["stochastic"]),
                         meta=meta)
    return header, ref


def write_entry_atomic(path: Path, data: bytes) -> None:
    """tmp file in the same folder, fsync, rename over ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            _write_all(f, data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _write_all(f: io.BufferedWriter | Any, data: bytes) -> None:
    """The one place entry bytes are written (the fault test interrupts it here)."""
    f.write(data)


@dataclass
class CacheStats:
    hits: int = 0
    rendered: int = 0  # passes rendered
    launches: int = 0  # Mitsuba launches ``get`` took for them (shared: shared_launch)
    corrupt: int = 0
    waited_s: float = 0.0  # time spent waiting for another process's render of the same key

    def to_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)


Renderer = Callable[..., ReferenceImage]
# A timed render: (the pass's image, its timing: ``median_s`` and the ``times_s`` it is of).
Measurement = Callable[[], tuple[ReferenceImage, dict[str, Any]]]


@dataclass
class ReferenceCache:
    """A ``ReferenceSource`` that renders a pass only when no valid entry has its key.

    update : re-render every pass once in this process even if an entry exists (the explicit
             ``validate refs --update`` / ``--rt-update-refs``), replacing it atomically.
    share_launches : render a scene's missing deterministic passes in one launch on the first
             miss of one of them (``validate.reference.shared_launch``); with the default
             renderer only (a custom ``render`` renders one pass at a time).
    """

    root: Path
    variant: str | None = None
    update: bool = False
    render: Renderer | None = None  # default validate.reference.mitsuba.adapter.render_pass
    share_launches: bool = True
    stats: CacheStats = field(default_factory=CacheStats, init=False)
    messages: list[str] = field(default_factory=list, init=False)  # corrupt entries found
    _refreshed: set[str] = field(default_factory=set, init=False)
    _reported: set[Path] = field(default_factory=set, init=False)
    # rendered by a shared launch of this process, not yet handed out (by key)
    _produced: dict[str, ReferenceImage] = field(default_factory=dict, init=False)

    @classmethod
    def open(cls, cache_dir: str | os.PathLike[str] | None = None, *, create: bool = True,
             **kwargs: Any) -> ReferenceCache:
        """The cache at ``cache_dir`` (``cache_root``); ``create=False``: one that must exist
        (``refs --verify`` of a mistyped folder is an error, not an empty cache it made)."""
        root = cache_root(cache_dir)
        if not create:
            if not (root / "references").is_dir():
                raise CacheError(f"{root}: no reference cache there (no references/ folder)")
            return cls(root=root, **kwargs)
        try:
            (root / "references").mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise CacheError(f"{root}: cannot use as the reference cache: "
                             f"{err.strerror or err}") from None
        return cls(root=root, **kwargs)

    @property
    def folder(self) -> Path:
        return self.root / "references"

    def key(self, scene: Scene, spec: PassSpec, spp: int | None = None) -> CacheKey:
        from validate.reference.mitsuba import variants

        choice = variants.choose_variant(self.variant)
        return make_key(scene, spec, spp, choice.variant, choice.llvm_version,
                        choice.target_label)

    def path(self, digest: str) -> Path:
        return self.folder / digest[:2] / f"{digest}{ENTRY_SUFFIX}"

    # -- ReferenceSource -------------------------------------------------------------
    def get(self, scene: Scene, spec: PassSpec, *, spp: int | None = None
            ) -> tuple[ReferenceImage, bool]:
        from filelock import FileLock

        key = self.key(scene, spec, spp)
        path = self.path(key.digest)
        produced = self._produced.pop(key.digest, None)
        if produced is not None:  # rendered in this run by another pass's shared launch
            return produced, False
        fresh = not self.update or key.digest in self._refreshed
        if fresh:
            hit = self._read(path, key.digest, scene, spec)
            if hit is not None:
                self.stats.hits += 1
                return hit, True
        if self.share_launches and self.render is None and batchable(scene, spec, spp):
            shared = render_shared(self, scene, spec)
            if shared is not None:
                return shared, False
        path.parent.mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        with FileLock(str(path) + ".lock"):
            waited = time.perf_counter() - start
            self.stats.waited_s += waited
            if fresh:
                # another process may have rendered it while we waited for the lock
                hit = self._read(path, key.digest, scene, spec)
                if hit is not None:
                    self.stats.hits += 1
                    return hit, True
            self._remove_stale_temporaries(path)
            ref = self._render(scene, spec, spp)
            ref.meta["cache_key"] = key.digest
            write_entry_atomic(path, encode_entry(key, ref))
        self._refreshed.add(key.digest)
        self.stats.rendered += 1
        self.stats.launches += 1
        return ref, False

    def get_timed(self, scene: Scene, spec: PassSpec, measure: Measurement, *,
                  spp: int | None = None, retime: bool = False
                  ) -> tuple[ReferenceImage, dict[str, Any], bool]:
        """(image, timing, cached) of a pass whose render time is itself measured (see the
        module docstring). ``measure`` renders and times the pass; it runs only when the entry
        has no timing yet, under ``update`` (once per process), or with ``retime``."""
        from filelock import FileLock

        key = self.key(scene, spec, spp)
        path = self.path(key.digest)
        fresh = (not self.update and not retime) or key.digest in self._refreshed
        if fresh:
            hit = self._read_timed(path, key.digest, scene, spec)
            if hit is not None:
                self.stats.hits += 1
                return (*hit, True)
        path.parent.mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        with FileLock(str(path) + ".lock"):
            self.stats.waited_s += time.perf_counter() - start
            if fresh:
                hit = self._read_timed(path, key.digest, scene, spec)
                if hit is not None:
                    self.stats.hits += 1
                    return (*hit, True)
            self._remove_stale_temporaries(path)
            ref, timing = measure()
            timing = {**timing, "measured": time.time()}
            ref.meta["cache_key"] = key.digest
            write_entry_atomic(path, encode_entry(key, ref, timing))
        self._refreshed.add(key.digest)
        self.stats.rendered += 1
        return ref, timing, False

    # -- helpers ---------------------------------------------------------------------
    def _read_timed(self, path: Path, digest: str, scene: Scene, spec: PassSpec
                    ) -> tuple[ReferenceImage, dict[str, Any]] | None:
        header = self._read_header(path, digest, scene, spec)
        if header is None or not isinstance(header[0].get("timing"), dict):
            return None
        return header[1], dict(header[0]["timing"])

    def _render(self, scene: Scene, spec: PassSpec, spp: int | None) -> ReferenceImage:
        if self.render is not None:
            return self.render(scene, spec, variant=self.variant, spp=spp)
        from validate.reference.mitsuba.adapter import render_pass

        return render_pass(scene, spec, variant=self.variant, spp=spp)

    def _read(self, path: Path, digest: str, scene: Scene, spec: PassSpec
              ) -> ReferenceImage | None:
        entry = self._read_header(path, digest, scene, spec)
        return None if entry is None else entry[1]

    def _read_header(self, path: Path, digest: str, scene: Scene, spec: PassSpec
                     ) -> tuple[dict[str, Any], ReferenceImage] | None:
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            return None
        try:
            header, ref = decode_entry(data, digest)
        except CorruptEntry as err:
            if path not in self._reported:
                self._reported.add(path)
                self.stats.corrupt += 1
                msg = (f"reference cache entry {path} ({scene.file}: pass {spec.name}) is "
                       f"corrupt: {err}; re-rendering it")
                self.messages.append(msg)
                log.warning(msg)
            return None
        ref.meta["cache_key"] = digest
        return header, ref

    @staticmethod
    def _remove_stale_temporaries(path: Path) -> None:
        """Temporary files of this key left by a killed writer (we hold the key's lock)."""
        for tmp in path.parent.glob(f".{path.name}.*.tmp"):
            tmp.unlink(missing_ok=True)

    # -- maintenance -----------------------------------------------------------------
    def entries(self) -> list[Path]:
        return sorted(self.folder.glob(f"*/*{ENTRY_SUFFIX}"))

    def verify(self) -> list[tuple[Path, str]]:
        """Every entry whose checks fail, with the reason (an empty list: the cache is intact)."""
        bad = []
        for p in self.entries():
            try:
                decode_entry(p.read_bytes(), p.name[: -len(ENTRY_SUFFIX)])
            except CorruptEntry as err:
                bad.append((p, str(err)))
        return bad
