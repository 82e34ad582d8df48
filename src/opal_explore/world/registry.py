"""The public benchmark scenes by name: where each file lives (repository, pinned commit, path),
its sha256, and the scene box it is flown in; fetched on request into the user cache.

The files are not part of opal_explore and are not redistributed with it (FALCON's repository
ships no licence file): ``opal scenes fetch NAME`` downloads them for the user from their
authors' repositories, or imports a copy the user already has (``--from DIR``), checks the
sha256, and writes the scene YAML beside the file. ``load_scene("complex_office")`` then finds
it by name. Layout in the cache: ``<cache>/scenes/<file>`` and ``<cache>/scenes/<name>.yaml``.

A file counts as fetched only when its YAML exists: the file is written to a temporary name,
checked and renamed first, the YAML (written atomically) last, so a download that stopped
half-way never counts.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import yaml

from opal_explore.config import SceneFetchConfig
from opal_explore.errors import OpalInputError
from opal_explore.io import atomic_write_text
from opal_explore.paths import cache_dir

FALCON = ("HKUST-Aerial-Robotics/FALCON", "7f7983c1ae0d7299fff6c4abe7455db682243fa0")
FUEL = ("HKUST-Aerial-Robotics/FUEL", "662dd23c7b52b258d3c4a0155ff6632118e8984f")
HABITAT = ("facebookresearch/habitat-sim", "acbe6f4922e68145e401e55c30f9dfea460a3f24")  # tag v0.3.3

IDENTITY = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))


def _y_up(tx: float, ty: float, tz: float) -> tuple[tuple[float, ...], ...]:
    """FALCON's Y-up meshes to the z-up world: x_w = -z_s + tx, y_w = -x_s + ty, z_w = y_s + tz."""
    return ((0.0, 0.0, -1.0, tx), (-1.0, 0.0, 0.0, ty), (0.0, 1.0, 0.0, tz), (0.0, 0.0, 0.0, 1.0))


@dataclass(frozen=True)
class RegisteredScene:
    """One benchmark scene: a file at a pinned commit of a public repository, and its box."""

    name: str
    repo: str  # OWNER/REPO on GitHub
    commit: str  # 40 hex digits: the file never changes under the same URL
    path: str  # inside the repository
    sha256: str
    world_from_source: tuple[tuple[float, ...], ...]  # 4x4 row-major
    bounds_min: tuple[float, float, float]  # world frame, m
    bounds_max: tuple[float, float, float]
    starts: tuple[tuple[float, float, float], ...]  # world frame, m; empty: sampled by load_scene
    licence: str  # what the user is told about the file's terms
    description: str
    downloadable: bool = True  # False: import only (``--from DIR``)

    @property
    def filename(self) -> str:
        return PurePosixPath(self.path).name

    def url(self, base: str) -> str:
        """``BASE/OWNER/REPO/COMMIT/PATH`` (raw.githubusercontent.com's layout)."""
        return f"{base.rstrip('/')}/{self.repo}/{self.commit}/{self.path}"

    def size_m(self) -> tuple[float, float, float]:
        return tuple(round(b - a, 3) for a, b in zip(self.bounds_min, self.bounds_max, strict=True))  # type: ignore[return-value]


_FALCON_LICENCE = "FALCON's repository has no licence file: downloaded for you, not redistributed"
_FUEL_LICENCE = "FUEL (GPL-3.0 repository): downloaded for you, not redistributed"

REGISTRY: dict[str, RegisteredScene] = {
    s.name: s
    for s in (
        RegisteredScene("complex_office", *FALCON, "uav_simulator/map_render/resource/complex_office.stl",
                        "0f6fee9dca40470ed80d48eca63ceec7984ed872a81d52d2ee5dc0c53817d99e",
                        _y_up(15.5, 15.5, -0.5), (-15.0, -15.0, 0.0), (15.0, 15.0, 2.0), ((0.0, 0.0, 1.0),),
                        _FALCON_LICENCE, "FALCON benchmark: plain office floor, binary STL (Y-up)"),
        RegisteredScene("octa_maze", *FALCON, "uav_simulator/map_render/resource/octa_maze.stl",
                        "a9371fcf0066f20e469c0ca94e21f3947004e5d84ce6c2a1b4cf016d1d0a9927",
                        _y_up(17.5, 17.5, -0.5), (-17.3, -17.3, 0.0), (17.3, 17.3, 2.0), ((0.0, 0.0, 1.0),),
                        _FALCON_LICENCE, "FALCON benchmark: octagonal maze, binary STL (Y-up)"),
        RegisteredScene("duplex_office", *FALCON, "uav_simulator/map_render/resource/duplex_office.stl",
                        "7834c676d8179fb4b4b7c0824b29ffd490d11ed36a48074702ecb94919287c79",
                        _y_up(10.0, 10.0, -0.3), (-10.0, -10.0, 0.0), (10.0, 10.0, 4.0), ((-9.0, 0.0, 1.0),),
                        _FALCON_LICENCE, "FALCON benchmark: two-storey office, binary STL (Y-up)"),
        RegisteredScene("darpa_tunnel", *FALCON, "uav_simulator/map_render/resource/darpa_tunnel.pcd",
                        "45965df9a491b3de316661d4f7ecb73bb94874283351945b2b64453ce0f00c94",
                        IDENTITY, (-23.0, -3.0, 0.0), (19.0, 17.0, 2.0), ((0.0, 0.0, 1.0),),
                        _FALCON_LICENCE, "FALCON benchmark: DARPA SubT tunnel scan, point cloud"),
        RegisteredScene("pillar", *FUEL, "uav_simulator/map_generator/resource/pillar.pcd",
                        "609cab63db1209be0d0390931782eb702859a0d85964a7f3ff8394966ec23414",
                        IDENTITY, (-7.0, -13.5, 0.0), (7.0, 13.5, 2.0), ((0.0, 0.0, 1.0),),
                        _FUEL_LICENCE, "FUEL benchmark: pillars, point cloud"),
        RegisteredScene("simple_room", *HABITAT, "data/test_assets/scenes/simple_room.glb",
                        "8ff7ad895a5cd62780f2950955966804e0acf00de1d469f51e91de3a5aefce20",
                        IDENTITY, (-5.2, -5.3, 0.0), (5.2, 5.3, 2.1), (),
                        "habitat-sim test asset, MIT licence",
                        "habitat-sim test room: floor, table and box, no walls, glTF binary (z up)"),
    )
}


def registry_names() -> list[str]:
    return list(REGISTRY)


def scenes_dir() -> Path:
    """Where fetched scenes live: ``<user cache folder>/scenes`` (not created here)."""
    return cache_dir() / "scenes"


def scene_yaml_path(name: str) -> Path:
    return scenes_dir() / f"{name}.yaml"


def fetched_yaml(name: str) -> Path | None:
    """The fetched scene's YAML, or None when the scene has not been fetched (or only half)."""
    entry = REGISTRY.get(name)
    if entry is None:
        return None
    path = scene_yaml_path(name)
    return path if path.is_file() and (scenes_dir() / entry.filename).is_file() else None


def not_fetched_message(name: str) -> str:
    """One line: how to get a registered scene that is not in the cache."""
    return (f"benchmark scene {name!r} is not fetched: run 'opal scenes fetch {name}' (downloads it "
            f"from its authors' repository) or 'opal scenes fetch --from DIR {name}' (a copy you have)")


def resolve_names(names: list[str]) -> list[RegisteredScene]:
    """Registry entries of ``names`` (``all`` = every entry), in order, without repeats."""
    if not names:
        raise OpalInputError(f"name the scenes to fetch (known: {', '.join(REGISTRY)}, or all)")
    out: list[RegisteredScene] = []
    for n in names:
        entries = list(REGISTRY.values()) if n == "all" else [REGISTRY.get(n)]
        if entries[0] is None:
            raise OpalInputError(f"unknown benchmark scene {n!r} (known: {', '.join(REGISTRY)}, or all)")
        out.extend(e for e in entries if e not in out)
    return out


def mirror_base(cfg: SceneFetchConfig) -> str:
    """The base URL: ``$OPAL_SCENE_MIRROR`` when set, else ``cfg.base_url``."""
    base = os.environ.get(cfg.mirror_env, "").strip() or cfg.base_url
    if not base.startswith(("http://", "https://")):
        raise OpalInputError(f"{cfg.mirror_env}={base!r}: expected an http:// or https:// URL")
    return base


def scene_yaml_text(entry: RegisteredScene) -> str:
    """The scene YAML written beside the fetched file (format: docs/scenes.md)."""
    data: dict = {
        "name": entry.name,
        "source": entry.filename,
        "world_from_source": [list(r) for r in entry.world_from_source],
        "bounds": {"min": list(entry.bounds_min), "max": list(entry.bounds_max)},
    }
    if entry.starts:
        data["starts"] = [list(s) for s in entry.starts]
    head = (f"# {entry.name}: {entry.description}\n"
            f"# {entry.repo} @ {entry.commit}: {entry.path}\n"
            f"# sha256 {entry.sha256}; {entry.licence}\n"
            "# written by 'opal scenes fetch' (rewritten on every fetch)\n")
    return head + yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


def _sha256(path: Path) -> str:
    from pooch import file_hash

    return file_hash(str(path), alg="sha256")


def _progress(cfg: SceneFetchConfig, name: str):
    """A byte progress bar that shows itself only after ``cfg.progress_after_s`` (tqdm's delay)."""
    from tqdm import tqdm

    class _Bar(tqdm):
        def __bool__(self) -> bool:  # pooch tests the bar before each update; tqdm's truth is total > 0
            return True

        def reset(self, total: float | None = None) -> None:
            """pooch resets the bar before its final update: tqdm's reset would draw it at once,
            also for a download shorter than the delay (and close would leave it standing)."""
            self.n = 0
            if total is not None:
                self.total = total

    return _Bar(total=0, unit="B", unit_scale=True, ncols=79, desc=name, leave=False,
                delay=cfg.progress_after_s)


def _download(entry: RegisteredScene, url: str, tmp: Path, cfg: SceneFetchConfig) -> None:
    """Stream ``url`` into ``tmp`` with pooch's HTTP downloader; one-line OpalInputError on failure."""
    import requests
    from pooch import HTTPDownloader

    hint = f"or import a copy you have: opal scenes fetch --from DIR {entry.name}"
    bar = _progress(cfg, entry.name)
    try:
        HTTPDownloader(progressbar=bar, chunk_size=cfg.chunk_bytes, timeout=cfg.timeout_s)(url, str(tmp), None)
    except requests.exceptions.HTTPError as exc:
        status = exc.response.status_code if exc.response is not None else "?"
        raise OpalInputError(f"cannot download {url}: HTTP {status}; {hint}") from exc
    except (requests.exceptions.ConnectionError, requests.exceptions.Timeout) as exc:
        kind = "timed out" if isinstance(exc, requests.exceptions.Timeout) else "cannot connect"
        raise OpalInputError(f"cannot download {url}: {kind} (no network?); {hint}") from exc
    except (requests.exceptions.RequestException, OSError) as exc:
        raise OpalInputError(f"cannot download {url}: {type(exc).__name__}; {hint}") from exc
    finally:
        bar.close()


def fetch_scene(entry: RegisteredScene, from_dir: Path | None = None, cfg: SceneFetchConfig | None = None,
                say: Callable[[str], None] = print) -> Path:
    """Make ``entry`` fetched: download it (or copy it from ``from_dir``, found by its base name),
    check its sha256, move it into the cache, write its YAML; returns the YAML's path.

    A file already in the cache with the right sha256 is kept. On any failure nothing new is
    left in the cache (the temporary file is removed) and an OpalInputError names the problem.
    """
    cfg = cfg or SceneFetchConfig()
    folder = scenes_dir()
    target = folder / entry.filename
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OpalInputError(f"cannot create the scene cache {folder}: {exc.strerror or exc}") from exc
    if target.is_file() and _sha256(target) == entry.sha256:
        say(f"{entry.name}: already in the cache ({target})")
    else:
        if from_dir is not None:
            src = from_dir / entry.filename
            if not src.is_file():
                raise OpalInputError(f"{entry.name}: {entry.filename} is not in {from_dir}")
            where = str(src)
        else:
            if not entry.downloadable:
                raise OpalInputError(f"{entry.name} is import only: opal scenes fetch --from DIR "
                                     f"{entry.name} (DIR holding {entry.filename})")
            where = entry.url(mirror_base(cfg))
        fd, tmp_name = tempfile.mkstemp(dir=folder, prefix=f".{entry.filename}.", suffix=".part")
        os.close(fd)
        tmp = Path(tmp_name)
        try:
            t0 = time.perf_counter()
            if from_dir is not None:
                try:
                    shutil.copyfile(where, tmp)
                except OSError as exc:
                    raise OpalInputError(f"{entry.name}: cannot read {where}: {exc.strerror or exc}") from exc
            else:
                say(f"{entry.name}: downloading {where}")
                _download(entry, where, tmp, cfg)
            got = _sha256(tmp)
            if got != entry.sha256:
                raise OpalInputError(f"{entry.name}: sha256 of {where} is {got}, expected {entry.sha256}: "
                                     "not kept (a changed or damaged file)")
            os.chmod(tmp, 0o644)
            os.replace(tmp, target)
        finally:
            tmp.unlink(missing_ok=True)
        size_kb = target.stat().st_size / 1000
        verb = "imported" if from_dir is not None else "downloaded"
        say(f"{entry.name}: {verb} {size_kb:.1f} kB in {time.perf_counter() - t0:.1f} s, sha256 ok")
    yaml_path = scene_yaml_path(entry.name)
    atomic_write_text(yaml_path, scene_yaml_text(entry))
    say(f"{entry.name}: scene {yaml_path}")
    return yaml_path


def fetch_scenes(names: list[str], from_dir: str | Path | None = None, cfg: SceneFetchConfig | None = None,
                 say: Callable[[str], None] = print) -> list[Path]:
    """``opal scenes fetch``: every named scene (``all`` = the registry), stopping at the first
    failure (the scenes fetched before it stay fetched). With ``from_dir`` and ``all``, the
    scenes whose file ``from_dir`` lacks are skipped with a note (at least one must be there)."""
    entries = resolve_names(names)
    folder = None
    if from_dir is not None:
        folder = Path(from_dir).expanduser()
        if not folder.is_dir():
            raise OpalInputError(f"--from {from_dir}: not a folder")
        if "all" in names:
            absent = [e.name for e in entries if not (folder / e.filename).is_file()]
            entries = [e for e in entries if e.name not in absent]
            if not entries:
                raise OpalInputError(f"--from {from_dir}: none of the scene files is there "
                                     f"({', '.join(e.filename for e in REGISTRY.values())})")
            if absent:
                say(f"not in {folder}: {', '.join(absent)} (skipped)")
    else:
        say("The benchmark scenes are not part of opal_explore and are not redistributed with it: "
            "they are downloaded for you from their authors' public repositories at pinned commits "
            "and checked against their sha256 (FALCON's repository has no licence file).")
    return [fetch_scene(e, folder, cfg, say) for e in entries]
