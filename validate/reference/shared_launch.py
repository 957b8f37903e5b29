"""The reference cache's shared launches: on a miss of a deterministic pass, every missing
deterministic pass of that scene is rendered in one Mitsuba launch
(``validate.reference.mitsuba.adapter.render_passes``) and each is stored in its OWN entry,
under its own key, exactly as a launch of its own would have stored it.

- Only the missing passes are rendered: a scene whose passes are partly cached renders the rest.
- Locks: the writer holds the lock of every key it renders, taken in sorted order (two
  processes asking for overlapping sets cannot deadlock), and re-checks each entry after taking
  its lock: one render per key, as for single passes.
- Time: each pass's ``time_s`` is an equal share of its launch, so that the render times of a
  scene's uncached passes add up to the launches' time; ``meta["launch"]`` records the whole
  launch's seconds and the passes it produced.
- A pass rendered by a shared launch is handed out once as rendered (``cached`` False: it was
  rendered in this run), later requests read its entry.
"""

from __future__ import annotations

import contextlib
import time
from typing import TYPE_CHECKING

from validate.reference.mitsuba.adapter import ReferenceImage, batch_specs, render_passes
from validate.scene.model import Scene
from validate.scene.passes import PassSpec

if TYPE_CHECKING:
    from validate.reference.cache import CacheKey, ReferenceCache


def render_shared(cache: ReferenceCache, scene: Scene, spec: PassSpec) -> ReferenceImage | None:
    """Render ``spec`` and the scene's other missing deterministic passes in one launch, write
    each entry, and return ``spec``'s image; None when another process wrote ``spec`` meanwhile
    (the caller then reads it)."""
    from filelock import FileLock

    from validate.reference.cache import encode_entry, write_entry_atomic

    specs = batch_specs(scene)
    if spec not in specs:
        specs.append(spec)
    keys: dict[str, CacheKey] = {s.name: cache.key(scene, s) for s in specs}
    missing = [s for s in specs if _missing(cache, scene, s, keys[s.name])]
    if spec not in missing:
        return None
    paths = {s.name: cache.path(keys[s.name].digest) for s in missing}
    start = time.perf_counter()
    with contextlib.ExitStack() as held:
        for name in sorted(paths, key=lambda n: keys[n].digest):
            paths[name].parent.mkdir(parents=True, exist_ok=True)
            held.enter_context(FileLock(str(paths[name]) + ".lock"))
        cache.stats.waited_s += time.perf_counter() - start
        # another process may have rendered some of them while we waited for the locks
        missing = [s for s in missing if _missing(cache, scene, s, keys[s.name])]
        if spec not in missing:
            return None
        for s in missing:
            cache._remove_stale_temporaries(paths[s.name])
        images = render_passes(scene, missing, variant=cache.variant)
        for s in missing:
            ref = images[s.name]
            ref.meta["cache_key"] = keys[s.name].digest
            write_entry_atomic(paths[s.name], encode_entry(keys[s.name], ref))
            cache._refreshed.add(keys[s.name].digest)
            cache.stats.rendered += 1
            if s != spec:
                cache._produced[keys[s.name].digest] = ref
        cache.stats.launches += len({tuple(r.meta.get("launch", {}).get("passes", [name]))
                                     for name, r in images.items()})
    return images[spec.name]


def _missing(cache: ReferenceCache, scene: Scene, spec: PassSpec, key: CacheKey) -> bool:
    """No valid entry (or, under ``update``, none rendered by this process yet)."""
    if key.digest in cache._produced:
        return False
    if cache.update and key.digest not in cache._refreshed:
        return True
    return cache._read(cache.path(key.digest), key.digest, scene, spec) is None
