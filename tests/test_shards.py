"""``validate run --shard K/N`` and ``validate merge``: the split is a partition, and shards 1/2
and 2/2 merged give the same results.json verdicts and metrics as one whole run (the same
scenes, the same sweep, the same reference cache)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from tests.conftest import REFERENCE_SCENES
from validate.cli import main as cli
from validate.judge import baselines
from validate.shards import ShardError, parse_shard

SCENES = ("point_plane_red.toml", "spot_plane_cone.toml", "directional_plane_tilted.toml")

REGRESSING = "point_plane_red"

# A two-point sweep of the cheapest scene (raster ssaa 1, 2 against ssaa 4), so that sweeps are
# dealt and merged too.
SWEEP = """\
name = "tiny_ssaa"
description = "ssaa 1, 2 against 4 on the red plane"
scene = "../point_plane_red.toml"

[converged]
"render.ssaa" = 4

[[vary]]
key = "render.ssaa"
values = [1, 2]
"""


# -- the split ------------------------------------------------------------------------------
@pytest.mark.parametrize("count", [1, 2, 3, 7])
def test_shards_partition_the_names_by_sorted_round_robin(count: int) -> None:
    names = ["delta", "alpha", "echo", "charlie", "bravo"]
    taken = [parse_shard(f"{k}/{count}").select(names) for k in range(1, count + 1)]
    flat = sorted(i for part in taken for i in part)
    assert flat == list(range(len(names)))  # every item exactly once
    ranks = {n: i for i, n in enumerate(sorted(names))}
    for k, part in enumerate(taken, start=1):
        assert all(ranks[names[i]] % count == k - 1 for i in part)
        assert part == sorted(part)  # run order kept inside a shard
        assert all(parse_shard(f"{k}/{count}").owns(names[i], names) for i in part)


def test_the_split_does_not_depend_on_the_order_given() -> None:
    names = ["b", "a", "d", "c"]
    first = {names[i] for i in parse_shard("1/2").select(names)}
    second = {list(reversed(names))[i] for i in parse_shard("1/2").select(list(reversed(names)))}
    assert first == second == {"a", "c"}


@pytest.mark.parametrize("text", ["", "1", "0/2", "3/2", "1/0", "a/b", "1/2/3", "-1/2"])
def test_bad_shard_values_are_named(text: str) -> None:
    with pytest.raises(ShardError, match="--shard"):
        parse_shard(text)


# -- run, shard, merge ----------------------------------------------------------------------
def _run(*argv: str) -> int:
    return cli.main(list(argv))


def _results(folder: Path) -> dict:  # type: ignore[type-arg]
    return json.loads((folder / "results.json").read_text())


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory, gl_context, mitsuba_variant):  # type: ignore[no-untyped-def]
    """(scene folder, whole run, shard 1/2, shard 2/2, merged) run folders."""
    root = tmp_path_factory.mktemp("shards")
    scenes = root / "scenes"
    (scenes / "sweeps").mkdir(parents=True)
    for name in SCENES:
        shutil.copy(REFERENCE_SCENES / name, scenes / name)
    (scenes / "sweeps" / "tiny_ssaa.toml").write_text(SWEEP)
    common = ["--cache-dir", str(root / "cache"), "--frames", "0", "-q"]
    codes = {}
    for shard in ("1/2", "2/2"):
        out = root / f"shard{shard[0]}"
        codes[shard] = _run("run", str(scenes), "--shard", shard, "--out", str(out), *common)
    # a baseline accepted from the shards' records, one scene's rel_mae set below anything a
    # run can measure so that it regresses: the merge must find that without the shards having
    # seen the baseline (they ran before it existed)
    records = {e["name"]: e["baseline_record"]
               for shard in ("shard1", "shard2") for e in _results(root / shard)["scenes"]}
    records[REGRESSING]["metrics"]["rel_mae"]["value"] = -1.0
    baselines.write(scenes / "baseline.json",
                    baselines.build(records, scenes / "baseline.json", {}))
    codes["whole"] = _run("run", str(scenes), "--out", str(root / "whole"), *common)
    codes["merge"] = _run("merge", str(root / "shard2"), str(root / "shard1"),
                          "--out", str(root / "merged"))
    return root, codes


JUDGED = ("name", "file", "passed", "status", "reasons", "too_noisy", "error", "tolerance",
          "metrics", "silhouette", "background", "max_rel_excess", "pixel_counts",
          "deviations", "flip", "noise")


def _judged(entry: dict) -> dict:  # type: ignore[type-arg]
    out = {k: entry.get(k) for k in JUDGED}
    out["passes"] = {n: {k: v for k, v in p.items() if k not in ("reference_s", "reference_render_s", "cached")}
                     for n, p in entry["passes"].items()}
    out["baseline_record"] = {k: v for k, v in entry["baseline_record"].items()
                              if k not in ("raster_ms",)}
    return out


@pytest.mark.slow
def test_merged_shards_equal_the_whole_run(runs) -> None:  # type: ignore[no-untyped-def]
    root, codes = runs
    whole, merged = _results(root / "whole"), _results(root / "merged")
    shard1, shard2 = _results(root / "shard1"), _results(root / "shard2")
    # the shards hold disjoint parts: sorted names dealt round-robin
    names = sorted(e["name"] for e in whole["scenes"])
    assert [e["name"] for e in shard1["scenes"]] == [n for n in
                                                    (e["name"] for e in whole["scenes"])
                                                    if names.index(n) % 2 == 0]
    assert len(shard1["scenes"]) + len(shard2["scenes"]) == len(SCENES)
    assert [s["name"] for s in shard1["sweeps"] + shard2["sweeps"]] == ["tiny_ssaa"]
    # merged: the same scenes in the same order, the same verdicts and metrics
    assert [e["name"] for e in merged["scenes"]] == [e["name"] for e in whole["scenes"]]
    for m, w in zip(merged["scenes"], whole["scenes"], strict=True):
        assert _judged(m) == _judged(w), m["name"]
        for key, rel in m["images"].items():
            assert (root / "merged" / rel).is_file(), (key, rel)
            assert set(m["images"]) == set(w["images"])
    assert merged["summary"] == whole["summary"]
    assert codes["merge"] == codes["whole"] == whole["summary"]["exit_code"]
    # the sweep: the same points and metrics, its files copied
    (ms,), (ws,) = merged["sweeps"], whole["sweeps"]
    assert ms["name"] == ws["name"] and ms["points"] == ws["points"]
    assert (root / "merged" / ms["path"]).is_file()
    assert ms["plots"] == ws["plots"] and ms["plots"]
    for rel in ms["plots"].values():
        assert rel.endswith(".svg") and (root / "merged" / rel).is_file(), rel
    msj = json.loads((root / "merged" / ms["path"]).read_text())
    wsj = json.loads((root / "whole" / ws["path"]).read_text())
    assert ([p["metrics"] for p in msj["points"]] == [p["metrics"] for p in wsj["points"]])
    # the comparison with the baseline is recomputed over every scene (no scene "not run")
    assert ({s["name"]: s["status"] for s in merged["regression"]["scenes"]}
            == {s["name"]: s["status"] for s in whole["regression"]["scenes"]})
    assert merged["regression"]["summary"] == whole["regression"]["summary"]
    assert merged["summary"]["regressions"] == [REGRESSING]
    assert merged["summary"]["verdict"] == "regressed" and codes["merge"] == 1
    assert all(not s["regression"]["found"] for s in (shard1, shard2))
    # the cache's counts add up over the shards; the provenance names them
    assert merged["cache"]["hits"] == shard1["cache"]["hits"] + shard2["cache"]["hits"]
    assert [s["shard"] for s in merged["provenance"]["shards"]] == ["1/2", "2/2"]
    # every shard digests every scene and sweep of the run, alike
    inputs = shard1["shard"]["inputs"]
    assert inputs == shard2["shard"]["inputs"]
    assert sorted(inputs["scenes"]) == sorted(e["name"] for e in whole["scenes"])
    assert list(inputs["sweeps"]) == ["tiny_ssaa"]
    assert (root / "merged" / "index.html").is_file()
    assert "shard" not in merged and "shard" not in whole


@pytest.mark.slow
def test_merge_refuses_an_incomplete_or_doubled_set(runs, capsys) -> None:  # type: ignore[no-untyped-def]
    root, _ = runs
    out = root / "bad"
    capsys.readouterr()
    assert _run("merge", str(root / "shard1"), "--out", str(out)) == 2
    err = capsys.readouterr().err.replace("\n", "")
    assert "shard.count" in err and "missing 2/2" in err
    assert _run("merge", str(root / "shard1"), str(root / "shard1"), "--out", str(out)) == 2
    assert "shard 1/2 is also" in capsys.readouterr().err.replace("\n", "")
    other = root / "other_code"
    shutil.copytree(root / "shard2", other)
    data = _results(other)
    data["shard"]["code"] = "0" * 64
    (other / "results.json").write_text(json.dumps(data))
    assert _run("merge", str(root / "shard1"), str(other), "--out", str(out)) == 2
    assert "another version of the code" in capsys.readouterr().err.replace("\n", "")
    assert _run("merge", str(root / "whole"), "--out", str(out)) == 2
    assert "only the folders of `validate run --shard K/N`" in capsys.readouterr().err.replace(
        "\n", "")
    assert _run("merge", str(root / "nowhere"), "--out", str(out)) == 2
    assert "no results.json" in capsys.readouterr().err
    assert not out.exists()  # nothing written
    assert not list(root.glob(".bad.*"))  # no staging left behind


def test_merge_renames_image_folders_two_shards_share(tmp_path: Path) -> None:
    """Synthetic shards (no rendering) whose scenes both live in scenes/s0: the merged folder
    keeps both, each entry pointing at its own copy, and the summary is recomputed."""
    from tests import runfolder
    from validate.jsonio import dumps
    from validate.report.merge import merge_runs

    alpha, beta = runfolder.default_scenes()[:2]  # alpha fails, beta passes
    folders = []
    for k, scene in enumerate((beta, alpha), start=1):  # shard 1 holds "beta": any order
        folder = runfolder.make_run(tmp_path / f"shard{k}", [scene])
        data = _results(folder)
        data["shard"] = {"index": k, "count": 2, "scenes": ["alpha", "beta"], "sweeps": [],
                         "baseline": None}
        (folder / "results.json").write_text(dumps(data))
        folders.append(folder)
    out = tmp_path / "merged"
    merged = json.loads(merge_runs(folders, out).read_text())
    assert [e["name"] for e in merged["scenes"]] == ["alpha", "beta"]
    dirs = {e["name"]: {Path(p).parts[1] for p in e["images"].values()}
            for e in merged["scenes"]}
    assert dirs["alpha"] != dirs["beta"] and all(len(d) == 1 for d in dirs.values())
    for e, k in zip(merged["scenes"], (2, 1), strict=True):
        for rel in e["images"].values():
            rel_in_shard = Path(*Path(rel).parts[:1], "s0", *Path(rel).parts[2:])
            assert (out / rel).read_bytes() == (tmp_path / f"shard{k}" / rel_in_shard
                                                ).read_bytes()
    assert merged["summary"]["verdict"] == "fail" and merged["summary"]["failed"] == 1
    assert merged["summary"]["passed"] == 1 and merged["summary"]["exit_code"] == 1
    assert "regression" not in merged  # the shards ran without a baseline
    assert (out / "index.html").is_file()
    assert len(list(out.glob("scenes/*/view.js"))) == 2


def test_run_rejects_a_bad_shard_before_rendering(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "out"
    assert _run("run", str(REFERENCE_SCENES / SCENES[0]), "--shard", "3/2",
                "--out", str(out), "--no-sweeps") == 2
    assert "--shard" in capsys.readouterr().err
    assert not out.exists()


def _synthetic_shards(root: Path, **shard_fields) -> list[Path]:  # type: ignore[no-untyped-def]
    """Two synthetic shards (no rendering) of a run of "alpha" and "beta", both passing:
    ``shard_fields`` {index: {results.json key: value}} overrides what one shard's file holds
    (``None`` removes the key)."""
    from tests import runfolder
    from validate.jsonio import dumps

    _, beta = runfolder.default_scenes()[:2]
    alpha = runfolder.Synthetic("alpha", lambda ref: ref.copy(), passed=True)
    folders = []
    for k, scene in enumerate((alpha, beta), start=1):
        folder = runfolder.make_run(root / f"shard{k}", [scene])
        data = _results(folder)
        data["shard"] = {"index": k, "count": 2, "scenes": ["alpha", "beta"], "sweeps": [],
                         "baseline": None, "code": "c" * 64}
        data["cache"] = {"dir": "/cache", "hits": k, "rendered": 2 * k, "launches": 3 * k,
                         "corrupt": 0, "waited_s": 0.0, "messages": []}
        for key, value in shard_fields.get(f"shard{k}", {}).items():
            where = data["shard"] if key.startswith("shard.") else data
            key = key.removeprefix("shard.")
            if value is None:
                where.pop(key, None)
            else:
                where[key] = value
        (folder / "results.json").write_text(dumps(data))
        folders.append(folder)
    return folders


def test_merge_counts_the_scene_files_that_did_not_load(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    """`validate run --keep-going` exits 2 for a scene file that does not load; every shard
    loads (and lists) it, and the merge must exit 2 as the whole run does, listing it once."""
    errors = [{"file": "/scenes/broken.toml", "key": "render.width",
               "message": "must be an integer, got string 'x'"}]
    folders = _synthetic_shards(tmp_path, shard1={"scene_errors": errors},
                                shard2={"scene_errors": errors})
    out = tmp_path / "merged"
    assert _run("merge", *map(str, folders), "--out", str(out)) == 2
    assert "1 scene file(s) did not load" in capsys.readouterr().err.replace("\n", " ")
    merged = _results(out)
    assert merged["summary"]["verdict"] == "error" and merged["summary"]["exit_code"] == 2
    assert merged["summary"]["passed"] == 2
    assert merged["scene_errors"] == errors
    # the cache's counts (launches included) add up over the shards
    assert {k: merged["cache"][k] for k in ("hits", "rendered", "launches")} == {
        "hits": 3, "rendered": 6, "launches": 9}


@pytest.mark.parametrize(("key", "value"), [
    ("shard.baseline", {"path": "scenes/baseline.json", "strict": False}),
    ("renderer", {"kind": "shader", "fragment": "phong.frag", "vertex": None, "features": []}),
    ("provenance", {"settings": {"variant_requested": None, "reference_spp_override": 64}}),
    # --reference-target native on one machine: its references have another round-off
    ("provenance", {"settings": {"variant_requested": None, "reference_spp_override": None,
                                 "reference_target_requested": "native"}}),
])
def test_merge_refuses_shards_run_with_other_settings_in_either_order(
        tmp_path, capsys, key, value) -> None:  # type: ignore[no-untyped-def]
    """One shard run with a baseline (or a user shader, or another --reference-spp) and the
    other without is not one run: the merge took the first folder's settings, so the verdict
    depended on the order of the folders (a regression found by shard 2 vanished when shard 1,
    run with --no-baseline, came first)."""
    folders = _synthetic_shards(tmp_path, shard2={key: value})
    out = tmp_path / "merged"
    for order in (folders, folders[::-1]):
        assert _run("merge", *map(str, order), "--out", str(out)) == 2
        err = capsys.readouterr().err.replace("\n", "")
        assert "the shards of one run use the same" in err, err
    assert not out.exists()


def test_merge_refuses_an_out_folder_that_holds_or_is_a_shard(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    """`validate merge out/shard1 out/shard2 --out out` replaced `out`, deleting the shards."""
    folders = _synthetic_shards(tmp_path / "out")
    before = {p: (p / "results.json").read_bytes() for p in folders}
    for out in (tmp_path / "out", folders[1], tmp_path):
        assert _run("merge", *map(str, folders), "--out", str(out)) == 2
        err = capsys.readouterr().err.replace("\n", "")
        assert f"--out {out}" in err and "shard folder" in err, err
    assert {p: (p / "results.json").read_bytes() for p in folders} == before
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["shard1", "shard2"]


@pytest.mark.parametrize(("key", "value", "message"), [
    ("shard.count", "2", "shard.count: must be a positive integer"),
    ("shard.scenes", "alpha", "shard.scenes: must be a list of names"),
    ("scenes", ["alpha"], "scenes: must be a list of records with a name"),
])
def test_merge_names_a_malformed_shard_record(tmp_path, capsys, key, value, message) -> None:  # type: ignore[no-untyped-def]
    folders = _synthetic_shards(tmp_path, shard1={key: value})
    assert _run("merge", *map(str, folders), "--out", str(tmp_path / "merged")) == 2
    err = capsys.readouterr().err.replace("\n", "")
    assert message in err and "shard1" in err, err
    assert not (tmp_path / "merged").exists()


def test_merge_refuses_to_lose_the_baseline_the_shards_found(tmp_path, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """The shards recorded a baseline path relative to their working directory and found it; a
    merge run elsewhere did not, and exited 0 for a run whose shard had regressed."""
    folders = _synthetic_shards(tmp_path / "shards", **{
        f"shard{k}": {"shard.baseline": {"path": "scenes/baseline.json", "strict": False},
                      "regression": {"found": True, "summary": {}, "scenes": []}}
        for k in (1, 2)})
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    out = tmp_path / "merged"
    assert _run("merge", *map(str, folders), "--out", str(out)) == 2
    err = capsys.readouterr().err.replace("\n", "")
    assert "scenes/baseline.json" in err and "--baseline" in err, err
    assert not out.exists()


def test_a_run_records_the_reference_target_it_asked_for(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """What the merge compares: the target requested, not the one in force (a machine that
    cannot pin the portable target runs its native one, and is still the same run)."""
    from validate.reference.mitsuba import targets
    from validate.report import results
    from validate.runner import RunSettings

    for name in ("native", "portable"):
        monkeypatch.setenv(targets.ENV_VAR, name)
        settings = results.provenance([], RunSettings())["settings"]
        assert settings["reference_target_requested"] == name


def _scene_folder(root: Path) -> Path:
    """A scene folder with a textured scene and its texture (no rendering)."""
    root.mkdir(parents=True)
    shutil.copy(REFERENCE_SCENES / "texture_plane_point_nearest.toml", root)
    (root / "textures").mkdir()
    shutil.copy(REFERENCE_SCENES / "textures" / "checker_marked.png", root / "textures")
    return root / "texture_plane_point_nearest.toml"


def test_a_scene_digest_is_its_content_not_its_folder(tmp_path: Path) -> None:
    from validate.scene.loader import load_scene
    from validate.shards import scene_digest

    one, two = _scene_folder(tmp_path / "a"), _scene_folder(tmp_path / "b")
    assert scene_digest(load_scene(one)) == scene_digest(load_scene(two))
    two.write_text(two.read_text().replace("\n", "\r\n"))  # another checkout's line endings
    assert scene_digest(load_scene(one)) == scene_digest(load_scene(two))
    png = two.parent / "textures" / "checker_marked.png"  # the same file name, other pixels
    from PIL import Image

    image = Image.open(png).convert("RGB")
    image.putpixel((0, 0), (1, 2, 3))
    image.save(png)
    assert scene_digest(load_scene(one)) != scene_digest(load_scene(two))
    # a change to how it is judged only (not what it renders) is another scene file too
    three = _scene_folder(tmp_path / "c")
    text = three.read_text()
    assert "\n[expect]\n" in text
    three.write_text(text.replace("\n[expect]\n", "\n[expect]\nrel_mae = 1e-5\n", 1))
    assert scene_digest(load_scene(three)) != scene_digest(load_scene(one))


def test_merge_refuses_shards_that_ran_other_scene_files(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    """Shards run on scene folders holding the same names (another checkout: a scene edited in
    between, or another folder) merged into a run nobody ran; the scene is named, either order."""
    inputs = {"scenes": {"alpha": "a" * 64, "beta": "b" * 64}, "sweeps": {}}
    edited = {"scenes": {"alpha": "a" * 64, "beta": "e" * 64}, "sweeps": {}}
    folders = _synthetic_shards(tmp_path, shard1={"shard.inputs": inputs},
                                shard2={"shard.inputs": edited})
    out = tmp_path / "merged"
    for order in (folders, folders[::-1]):
        assert _run("merge", *map(str, order), "--out", str(out)) == 2
        err = capsys.readouterr().err.replace("\n", "")
        assert f"{order[1] / 'results.json'}: shard.inputs.scenes.beta" in err, err
        assert "not shards of one run" in err
    assert not out.exists() and not list(tmp_path.glob(".merged.*"))
    # the same inputs merge
    same = _synthetic_shards(tmp_path / "same", shard1={"shard.inputs": inputs},
                             shard2={"shard.inputs": inputs})
    assert _run("merge", *map(str, same), "--out", str(out)) == 0


def test_merge_names_every_machine_of_the_shards(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Shards on two GL drivers: the merged provenance was the first shard's alone, and the
    page said every scene (and every time) came from its GL renderer."""
    other = "llvmpipe (LLVM 15.0.6, 128 bits)"
    folders = _synthetic_shards(tmp_path)
    data = _results(folders[1])
    data["provenance"]["gl"] = {"gl_renderer": other}
    for e in data["scenes"]:
        e["raster"]["gl_renderer"] = other
    (folders[1] / "results.json").write_text(json.dumps(data))
    out = tmp_path / "merged"
    assert _run("merge", *map(str, folders), "--out", str(out)) == 0
    shards = _results(out)["provenance"]["shards"]
    assert [s["gl"]["gl_renderer"] for s in shards] == ["llvmpipe (synthetic)", other]
    page = (out / "index.html").read_text()
    assert f"{other} (1 scene)" in page and "llvmpipe (synthetic) (1 scene)" in page
    assert "these scenes ran on 2" in page
