"""``opal scenes fetch`` / ``list`` and load_scene by a fetched name, against a loopback HTTP
server that serves a small generated room under the OWNER/REPO/COMMIT/PATH layout (a test-only
registry entry; ``OPAL_SCENE_MIRROR`` points at the server, ``OPAL_CACHE_DIR`` at tmp_path)."""

from __future__ import annotations

import hashlib
import http.server
import json
import re
import shutil
import socket
import threading
from functools import partial
from pathlib import Path

import numpy as np
import pytest
import trimesh

from opal_explore.cli import main
from opal_explore.config import SceneFetchConfig
from opal_explore.errors import OpalInputError
from opal_explore.world import load_scene, registry
from opal_explore.world.registry import REGISTRY, RegisteredScene, _y_up, fetch_scenes

REPO_NAME, COMMIT, PATH = "someone/scenes", "0123456789abcdef0123456789abcdef01234567", "maps/resource/room.stl"
WORLD_FROM_SOURCE = _y_up(1.5, 1.0, -0.5)


def _room_bytes(tmp: Path) -> bytes:
    """A 3 x 2 x 2 m open-top room (floor and four walls) in the world box [0,3]x[0,2]x[0,2],
    stored in a Y-up source frame: the registry's world_from_source must bring it back."""
    parts = []
    for ext, c in (((3.0, 2.0, 0.05), (1.5, 1.0, 0.025)),
                   ((0.1, 2.0, 2.0), (0.05, 1.0, 1.0)), ((0.1, 2.0, 2.0), (2.95, 1.0, 1.0)),
                   ((3.0, 0.1, 2.0), (1.5, 0.05, 1.0)), ((3.0, 0.1, 2.0), (1.5, 1.95, 1.0))):
        b = trimesh.creation.box(extents=ext)
        b.apply_translation(c)
        parts.append(b)
    mesh = trimesh.util.concatenate(parts)
    mesh.apply_transform(np.linalg.inv(np.array(WORLD_FROM_SOURCE)))
    path = tmp / "room-src.stl"
    mesh.export(path)
    return path.read_bytes()


@pytest.fixture
def room(tmp_path) -> bytes:
    return _room_bytes(tmp_path)


def _entry(data: bytes, sha256: str | None = None, name: str = "test_room") -> RegisteredScene:
    return RegisteredScene(name, REPO_NAME, COMMIT, PATH, sha256 or hashlib.sha256(data).hexdigest(),
                           WORLD_FROM_SOURCE, (0.0, 0.0, 0.0), (3.0, 2.0, 2.0), ((1.5, 1.0, 1.0),),
                           "test file", "a generated room")


class _Server:
    """A loopback HTTP server over a folder; ``paths`` lists the requests it got."""

    def __init__(self, root: Path, handler: type[http.server.BaseHTTPRequestHandler] | None = None):
        self.paths: list[str] = []
        paths = self.paths

        class Handler(http.server.SimpleHTTPRequestHandler):
            def do_GET(self):  # noqa: N802 - http.server's name
                paths.append(self.path)
                super().do_GET()

            def log_message(self, *args):  # quiet
                pass

        factory = handler or partial(Handler, directory=str(root))
        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), factory)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def env(tmp_path, monkeypatch):
    """Empty cache in tmp_path; returns the cache's scene folder."""
    monkeypatch.setenv("OPAL_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("OPAL_SCENE_MIRROR", raising=False)
    return tmp_path / "cache" / "scenes"


@pytest.fixture
def served(tmp_path, room, monkeypatch, env):
    """The room under www/OWNER/REPO/COMMIT/PATH, a server over www, the mirror pointing at it."""
    www = tmp_path / "www"
    (www / REPO_NAME / COMMIT / PATH).parent.mkdir(parents=True)
    (www / REPO_NAME / COMMIT / PATH).write_bytes(room)
    srv = _Server(www)
    monkeypatch.setenv("OPAL_SCENE_MIRROR", srv.url)
    yield srv
    srv.close()


def _closed_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _cli(args: list[str], capsys) -> tuple[int, str, str]:
    code = main(args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_fetch_downloads_checks_and_writes_a_yaml_that_loads_by_name(served, room, env, monkeypatch, capsys):
    monkeypatch.setitem(REGISTRY, "test_room", _entry(room))
    code, out, err = _cli(["scenes", "fetch", "test_room"], capsys)
    assert code == 0, err
    assert served.paths == [f"/{REPO_NAME}/{COMMIT}/{PATH}"]
    assert "not redistributed" in out and "sha256 ok" in out
    assert (env / "room.stl").read_bytes() == room
    assert sorted(p.name for p in env.iterdir()) == ["room.stl", "test_room.yaml"]  # no temporary left
    scene = load_scene("test_room")
    assert scene.name == "test_room"
    np.testing.assert_allclose(scene.bounds_min, [0, 0, 0])
    np.testing.assert_allclose(scene.bounds_max, [3, 2, 2])
    assert scene.grid.shape == (30, 20, 20)
    assert scene.occupied[:, :, 0].all()  # the floor is at z = 0 after the Y-up transform
    assert scene.occupied[0, :, 10].all() and scene.occupied[-1, :, 10].all()  # walls at x = 0 and 3
    assert not scene.occupied[5:25, 5:15, 2:].any()  # inside: free
    np.testing.assert_allclose(scene.starts, [[1.5, 1.0, 1.0]])
    # a second fetch keeps the verified file and sends no request
    code, out, _ = _cli(["scenes", "fetch", "test_room"], capsys)
    assert code == 0 and "already in the cache" in out and len(served.paths) == 1


def test_list_shows_fetched_and_not_fetched(served, room, monkeypatch, capsys):
    monkeypatch.setitem(REGISTRY, "test_room", _entry(room))
    code, out, _ = _cli(["scenes", "list"], capsys)
    rows = {line.split()[0]: line for line in out.splitlines() if line.strip()}
    assert code == 0 and "not fetched" in rows["test_room"] and "not fetched" in rows["complex_office"]
    assert "office-small" in rows  # the built-ins are still listed
    assert main(["scenes", "fetch", "test_room"]) == 0
    capsys.readouterr()
    _, out, _ = _cli(["scenes", "list"], capsys)
    rows = {line.split()[0]: line for line in out.splitlines() if line.strip()}
    assert re.search(r"\bfetched\b", rows["test_room"]) and "not fetched" not in rows["test_room"]
    assert "not fetched" in rows["complex_office"]


def test_checksum_mismatch_exits_2_and_keeps_nothing(served, room, env, monkeypatch, capsys):
    monkeypatch.setitem(REGISTRY, "test_room", _entry(room, sha256="0" * 64))
    code, _, err = _cli(["scenes", "fetch", "test_room"], capsys)
    assert code == 2 and "sha256" in err and "0" * 64 in err and hashlib.sha256(room).hexdigest() in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert list(env.iterdir()) == []
    assert registry.fetched_yaml("test_room") is None


def test_a_download_cut_short_never_counts_as_fetched(tmp_path, room, env, monkeypatch, capsys):
    class Short(http.server.BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802
            self.send_response(200)
            self.send_header("Content-Length", str(len(room)))
            self.end_headers()
            self.wfile.write(room[: len(room) // 3])  # then the connection closes

        def log_message(self, *args):
            pass

    srv = _Server(tmp_path, handler=Short)
    try:
        monkeypatch.setenv("OPAL_SCENE_MIRROR", srv.url)
        monkeypatch.setitem(REGISTRY, "test_room", _entry(room))
        code, _, err = _cli(["scenes", "fetch", "test_room"], capsys)
    finally:
        srv.close()
    assert code == 2  # the server was reached: a broken transfer, not "cannot connect"
    assert err == (f"opal: error: cannot download {srv.url}/{REPO_NAME}/{COMMIT}/{PATH}: ChunkedEncodingError; "
                   "or import a copy you have: opal scenes fetch --from DIR test_room\n")
    assert list(env.iterdir()) == []


def test_http_error_exits_2_naming_the_status(served, room, monkeypatch, capsys):
    monkeypatch.setitem(REGISTRY, "test_room", RegisteredScene(
        "test_room", REPO_NAME, COMMIT, "maps/resource/missing.stl", "1" * 64, WORLD_FROM_SOURCE,
        (0.0, 0.0, 0.0), (3.0, 2.0, 2.0), (), "test file", "absent"))
    code, _, err = _cli(["scenes", "fetch", "test_room"], capsys)
    assert code == 2 and "HTTP 404" in err and f"{served.url}/{REPO_NAME}/{COMMIT}/maps/resource/missing.stl" in err


def test_no_network_exits_2_with_the_url_and_the_from_alternative(room, env, monkeypatch, capsys):
    base = f"http://127.0.0.1:{_closed_port()}"
    monkeypatch.setenv("OPAL_SCENE_MIRROR", base)
    monkeypatch.setitem(REGISTRY, "test_room", _entry(room))
    code, _, err = _cli(["scenes", "fetch", "test_room"], capsys)
    assert code == 2 and "Traceback" not in err
    line = err.strip()
    assert "\n" not in line and f"{base}/{REPO_NAME}/{COMMIT}/{PATH}" in line
    assert "opal scenes fetch --from DIR test_room" in line
    assert list(env.iterdir()) == []  # the scene folder is made before the download: left empty


def test_from_dir_imports_by_base_name_checks_the_hash_and_needs_no_network(tmp_path, room, env, monkeypatch,
                                                                             capsys):
    monkeypatch.setenv("OPAL_SCENE_MIRROR", f"http://127.0.0.1:{_closed_port()}")  # would fail if used
    monkeypatch.setitem(REGISTRY, "test_room", _entry(room))
    mine = tmp_path / "mine"
    mine.mkdir()
    code, _, err = _cli(["scenes", "fetch", "--from", str(mine), "test_room"], capsys)
    assert code == 2 and "room.stl is not in" in err
    (mine / "room.stl").write_bytes(room[:-1] + bytes([room[-1] ^ 1]))  # one bit off
    code, _, err = _cli(["scenes", "fetch", "--from", str(mine), "test_room"], capsys)
    assert code == 2 and "sha256" in err and list(env.iterdir()) == []
    (mine / "room.stl").write_bytes(room)
    code, out, err = _cli(["scenes", "fetch", "--from", str(mine), "test_room"], capsys)
    assert code == 0, err
    assert "imported" in out and (env / "room.stl").read_bytes() == room
    assert load_scene("test_room").occupied[:, :, 0].all()


def test_from_dir_with_all_skips_the_files_the_folder_lacks(tmp_path, room, env, monkeypatch, capsys):
    monkeypatch.setitem(REGISTRY, "test_room", _entry(room))
    mine = tmp_path / "mine"
    mine.mkdir()
    code, _, err = _cli(["scenes", "fetch", "--from", str(mine), "all"], capsys)
    assert code == 2 and "none of the scene files" in err
    (mine / "room.stl").write_bytes(room)
    code, out, _ = _cli(["scenes", "fetch", "--from", str(mine), "all"], capsys)
    assert code == 0 and "complex_office" in out.splitlines()[0] and "skipped" in out.splitlines()[0]
    assert sorted(p.name for p in env.iterdir()) == ["room.stl", "test_room.yaml"]


def test_unknown_name_exits_2_listing_the_names(env, capsys):
    code, _, err = _cli(["scenes", "fetch", "complex_office", "nope"], capsys)
    assert code == 2 and "unknown benchmark scene 'nope'" in err
    assert all(n in err for n in ("complex_office", "octa_maze", "duplex_office", "darpa_tunnel", "pillar", "all"))
    assert not env.exists()  # checked before anything is fetched


def test_a_bad_mirror_value_is_named(room, monkeypatch, env, capsys):
    monkeypatch.setenv("OPAL_SCENE_MIRROR", "ftp.example.org")
    code, _, err = _cli(["scenes", "fetch", "complex_office"], capsys)
    assert code == 2 and "OPAL_SCENE_MIRROR='ftp.example.org'" in err


def test_an_unfetched_benchmark_scene_names_the_command(env):
    with pytest.raises(OpalInputError, match=r"not fetched: run 'opal scenes fetch complex_office'.*--from DIR"):
        load_scene("complex_office")


def test_a_slow_download_shows_a_progress_bar(tmp_path, room, env, monkeypatch, capsys):
    class Slow(http.server.BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802
            self.send_response(200)
            self.send_header("Content-Length", str(len(room)))
            self.end_headers()
            half = len(room) // 2
            self.wfile.write(room[:half])
            self.wfile.flush()
            threading.Event().wait(0.4)
            self.wfile.write(room[half:])

        def log_message(self, *args):
            pass

    srv = _Server(tmp_path, handler=Slow)
    try:
        monkeypatch.setenv("OPAL_SCENE_MIRROR", srv.url)
        monkeypatch.setitem(REGISTRY, "test_room", _entry(room))
        fetch_scenes(["test_room"], cfg=SceneFetchConfig(progress_after_s=0.1, chunk_bytes=1024), say=print)
    finally:
        srv.close()
    err = capsys.readouterr().err
    assert "test_room" in err and "B" in err  # tqdm's byte bar, on stderr
    assert (env / "room.stl").read_bytes() == room


def test_the_registry_pins_commits_and_hashes():
    for e in REGISTRY.values():
        assert re.fullmatch(r"[0-9a-f]{40}", e.commit) and re.fullmatch(r"[0-9a-f]{64}", e.sha256), e.name
        assert all(a < b for a, b in zip(e.bounds_min, e.bounds_max, strict=True)), e.name
        for s in e.starts:
            assert all(a <= v <= b for a, v, b in zip(e.bounds_min, s, e.bounds_max, strict=True)), e.name
        assert np.allclose(np.array(e.world_from_source)[3], [0, 0, 0, 1])
    assert REGISTRY["complex_office"].url("https://raw.githubusercontent.com") == (
        "https://raw.githubusercontent.com/HKUST-Aerial-Robotics/FALCON/7f7983c1ae0d7299fff6c4abe7455db682243fa0/"
        "uav_simulator/map_render/resource/complex_office.stl")
    assert np.array(REGISTRY["duplex_office"].world_from_source)[:3].tolist() == [
        [0, 0, -1, 10], [-1, 0, 0, 10], [0, 1, 0, -0.3]]
    assert REGISTRY["duplex_office"].starts == ((-9.0, 0.0, 1.0),)


def test_fetched_yaml_is_what_load_scene_reads(served, room, env, monkeypatch):
    """The written YAML round-trips through the scene YAML reader with the registry's numbers."""
    from opal_explore.world.loaders import read_scene_yaml

    monkeypatch.setitem(REGISTRY, "test_room", _entry(room))
    fetch_scenes(["test_room"], say=lambda _: None)
    desc = read_scene_yaml(env / "test_room.yaml")
    np.testing.assert_allclose(desc.world_from_source, WORLD_FROM_SOURCE)
    assert desc.source == (env / "room.stl").resolve()
    shutil.rmtree(env)
    assert registry.fetched_yaml("test_room") is None


def test_opal_explore_flies_a_fetched_scene_by_name(served, room, env, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(REGISTRY, "test_room", _entry(room))
    assert main(["scenes", "fetch", "test_room"]) == 0
    out = tmp_path / "run"
    code = main(["explore", "--scene", "test_room", "--method", "nearest", "--out", str(out), "--quiet",
                 "--set", "sim.max_distance_m=3"])
    assert code == 0, capsys.readouterr().err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scene"] == "test_room" and metrics["collisions"] == 0 and metrics["coverage_pct"] > 10


def test_a_folder_named_like_a_benchmark_scene_does_not_hide_it(served, room, env, monkeypatch, tmp_path, capsys):
    """Run folders are often named after their scene: a folder ``test_room`` in the working
    directory leaves the name to the fetched scene (only a file of that name takes precedence)."""
    monkeypatch.setitem(REGISTRY, "test_room", _entry(room))
    assert _cli(["scenes", "fetch", "test_room"], capsys)[0] == 0
    monkeypatch.chdir(tmp_path)
    (tmp_path / "test_room" / "fuel").mkdir(parents=True)
    assert load_scene("test_room").name == "test_room"
