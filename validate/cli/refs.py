"""``validate refs``: build, refresh or verify the cached Mitsuba references."""

from __future__ import annotations

import argparse
from typing import Any

from validate.cli.common import (
    DEFAULT_SCENES,
    EXIT_FAILED,
    EXIT_OK,
    cache_options,
    esc,
    load_all,
    make_console,
    quiet_option,
    reference_spp_option,
    scene_arguments,
    variant_options,
)


def cmd_refs(args: argparse.Namespace) -> int:
    import time

    from validate.reference.cache import ReferenceCache
    from validate.runner import RunSettings, reference_requests

    console = make_console()
    cache = ReferenceCache.open(args.cache_dir, variant=args.variant, update=args.update,
                                create=not args.verify)
    if args.verify:
        bad = cache.verify()
        for path, why in bad:
            console.print(f"[red]corrupt[/] {esc(path)}: {esc(why)}")
        console.print(f"{len(cache.entries())} entries in {esc(cache.folder)}, "
                      f"{len(bad)} corrupt")
        return EXIT_FAILED if bad else EXIT_OK
    scenes = load_all(args.scenes or [DEFAULT_SCENES])
    settings = RunSettings(variant=args.variant, reference_spp=args.reference_spp)
    for scene in scenes:
        start = time.perf_counter()
        before = (cache.stats.hits, cache.stats.rendered)
        for spec, spp in reference_requests(scene, settings):
            cache.get(scene, spec, spp=spp)
        hits = cache.stats.hits - before[0]
        rendered = cache.stats.rendered - before[1]
        if not args.quiet:
            console.print(f"{esc(scene.name):<36} {rendered} rendered, {hits} cached  "
                          f"{time.perf_counter() - start:.2f} s")
    console.print(f"reference cache {esc(cache.folder)}: {cache.stats.rendered} rendered, "
                  f"{cache.stats.hits} already cached, {cache.stats.corrupt} corrupt replaced")
    return EXIT_OK


def add_parser(sub: Any) -> None:
    p = sub.add_parser("refs", help="build or refresh the cached Mitsuba references",
                       description="Render every reference pass the scenes need that the cache "
                                   "lacks (or all of them with --update), so that later runs "
                                   "read them. Entries are keyed by everything that affects a "
                                   "pass; see validate/reference/cache.py.")
    scene_arguments(p)
    p.add_argument("--update", action="store_true",
                   help="re-render every pass even if it is cached, replacing the entries")
    p.add_argument("--verify", action="store_true",
                   help="check every entry's checksum instead (exit 1 if one is corrupt)")
    variant_options(p)
    reference_spp_option(p)
    cache_options(p, no_cache=False)
    quiet_option(p, "no per-scene output")
    p.set_defaults(func=cmd_refs)
