"""The language-model selectors against loopback servers (OpenAI chat completions and the Gemini
REST protocol that google-genai speaks), on hand-made beliefs: what each variant sends, the
frontier-view match, the fallbacks, the cache, the key, the prompt and the map slab."""

from __future__ import annotations

import io
import math
import os
from dataclasses import replace

import numpy as np
import pytest

from fakes import FakeFinder
from llm_servers import GeminiServer, OpenAIServer, valid_ids
from opal_explore.belief import Belief, PanFrame
from opal_explore.config import Config, LlmConfig
from opal_explore.decision import slab as topdown
from opal_explore.decision.llm_selector import LanguageModelSelector
from opal_explore.decision.prompt import FrontierLine, parse_answer, prompt_text
from opal_explore.decision.selectors import SelectionContext
from opal_explore.decision.tree import SelectionTree
from opal_explore.decision.vicinity import FrontierEval
from opal_explore.errors import OpalInputError, OpalRunError
from opal_explore.frontiers.finder import Frontier
from opal_explore.frontiers.viewpoints import Viewpoint
from opal_explore.geometry import Pose
from opal_explore.grid import GridSpec
from opal_explore.io import encode_png
from opal_explore.llm import open_client
from opal_explore.llm.base import ModelRequest
from opal_explore.llm.cache import cache_key

SERVERS = {"openai": OpenAIServer, "gemini": GeminiServer}
KEY = "sk-test-DO-NOT-LEAK-1234"
GRID = GridSpec.from_bounds((-8, -8, 0), (8, 8, 3), 0.1)


class FakeMap:
    grid = GRID

    def __init__(self):
        self.state = np.zeros(GRID.size, np.uint8)


def candidate(fid: int, xy, cost: float) -> FrontierEval:
    avg = np.array([xy[0], xy[1], 1.0])
    cells = GRID.flat(GRID.index_of(avg[None, :]))
    f = Frontier(id=fid, cells=np.asarray(cells, np.int64), average=avg,
                 viewpoints=[Viewpoint(pos=avg - np.array([1.0, 0, 0]), yaw=0.0, coverage=40)], tiny=False,
                 bbox=(np.zeros(3, int), np.zeros(3, int)))
    return FrontierEval(frontier=f, distance_m=float(np.hypot(*xy)), in_radius=True, admissible=True,
                        cost=cost, viewpoint_index=0, path_length_m=1.0)


def frames(step_deg: float = 30.0, yaw0: float = 0.0) -> list[PanFrame]:
    """One distinct solid-colour image per pan frame, yaw yaw0 + k * step."""
    n = int(round(360 / step_deg))
    return [PanFrame(yaw=yaw0 + math.radians(k * step_deg),
                     image=np.full((12, 16, 3), (10 * k, 255 - 10 * k, 7), np.uint8)) for k in range(n)]


# frontier 3 at bearing 0 deg, 5 at 95 deg, 8 at 180 deg: frames every 30 deg face all three
CANDIDATES = [candidate(5, (0.0 + 3 * math.cos(math.radians(95)), 3 * math.sin(math.radians(95))), 2.0),
              candidate(3, (3.0, 0.0), 1.0), candidate(8, (-3.0, 0.0), 3.0)]


def belief(cfg: Config, pan_frames=None) -> Belief:
    finder = FakeFinder([e.frontier for e in CANDIDATES])
    return Belief(pose=Pose(0.0, 0.0, 1.0, 0.0), t_s=12.0, omap=FakeMap(), frontiers=finder, planner=None,
                  cfg=cfg, trace=[np.array([-2.0, -1.0, 1.0]), np.array([0.0, 0.0, 1.0])],
                  pan_frames=frames() if pan_frames is None else pan_frames)


def llm_cfg(server, tmp_path=None, **kw) -> Config:
    return Config(llm=LlmConfig(provider=server.protocol, model="fake-model", base_url=server.base_url,
                                api_key_env="OPAL_TEST_KEY", timeout_s=kw.pop("timeout_s", 1.0), backoff_s=0.01,
                                **kw))


@pytest.fixture(autouse=True)
def _key(monkeypatch):
    monkeypatch.setenv("OPAL_TEST_KEY", KEY)


def context(cfg: Config, pan_frames=None, tree=None) -> SelectionContext:
    b = belief(cfg, pan_frames)
    return SelectionContext(belief=b, r_v_m=3.5, tree=tree, pan_frames=b.pan_frames)


def select(variant: str, cfg: Config, pan_frames=None, tree=None):
    sel = LanguageModelSelector(variant, client=open_client(cfg.llm))
    s = sel.select(CANDIDATES, context(cfg, pan_frames, tree))
    return sel, s


# -- what each variant sends ----------------------------------------------------------------------


@pytest.mark.parametrize("protocol", SERVERS)
@pytest.mark.parametrize("variant", ["v", "of", "l"])
def test_v_sends_the_slab_and_frames_of_the_frames_only_l_no_image(protocol, variant):
    with SERVERS[protocol](["valid-last"]) as srv:
        sel, s = select(variant, llm_cfg(srv))
        (req,) = srv.generation_requests
        images = srv.images_of(req["body"])
        prompt = srv.prompt_of(req["body"])
    assert s.chosen_id == 8 and s.info["fallback"] is None  # the model's choice, not the cheapest (3)
    fr = {e.id: e for e in CANDIDATES}
    frame_pngs = [encode_png(frames()[m["frame"]].image) for m in s.info["frames"]]
    assert [m["frontier"] for m in s.info["frames"]] == [3, 5, 8]  # ordered by frontier id
    if variant == "v":
        assert len(images) == 4 and images[1:] == frame_pngs
        slab = np.asarray(__import__("PIL.Image", fromlist=["Image"]).open(io.BytesIO(images[0])))
        assert slab.shape == (480, 480, 3)
        assert "Map visualization slabs" in prompt and "map slabs, visual pan frames" in prompt
    elif variant == "of":
        assert images == frame_pngs
        assert "Map visualization slabs" not in prompt and "visual pan frames" in prompt
    else:
        assert images == []
        assert "directional alignment score of its pan frame" in prompt and "attached" not in prompt.split(
            "Available frontiers include")[1].split("Constraints")[0]
    assert valid_ids(prompt) == [3, 5, 8]
    for fid in (3, 5, 8):
        assert f"planner cost is {fr[fid].cost:.2f}" in prompt
    assert s.info["provider"] == protocol and s.info["model"] == "fake-model"
    assert s.info["prompt_tokens"] == (120 if protocol == "openai" else 200)
    files = sel.evidence["query-0000"]
    assert sorted(k for k in files if k.endswith(".png")) == s.info["images"]
    assert b"Valid frontier IDs for this request are [3, 5, 8]" in files["prompt.txt"]


def test_the_key_goes_only_into_the_request_header():
    with OpenAIServer(["valid"]) as srv:
        select("l", llm_cfg(srv))
        req = srv.generation_requests[0]
    assert req["headers"]["authorization"] == f"Bearer {KEY}"
    with GeminiServer(["valid"]) as srv:
        select("l", llm_cfg(srv))
        req = srv.generation_requests[0]
    assert req["headers"]["x-goog-api-key"] == KEY
    assert KEY not in str(req["body"])


# -- the frontier-view match --------------------------------------------------------------------


def test_each_frontier_gets_the_frame_nearest_in_yaw_and_none_beyond_45_degrees():
    with OpenAIServer(["valid"]) as srv:
        cfg = llm_cfg(srv)
        # frames every 30 deg from 10 deg: frontier 3 (0 deg) -> 10 deg, 5 (95 deg) -> 100 deg,
        # 8 (180 deg) -> 190 deg; each 10 or 5 deg off
        _, s = select("of", cfg, pan_frames=frames(30.0, math.radians(10)))
        m = {x["frontier"]: x for x in s.info["frames"]}
        assert (m[3]["frame"], m[5]["frame"], m[8]["frame"]) == (0, 3, 6)
        assert m[3]["error_deg"] == pytest.approx(10.0, abs=0.01)
        assert m[5]["error_deg"] == pytest.approx(5.0, abs=0.01)
        assert m[3]["alignment"] == pytest.approx(1 - 10 / 45, abs=1e-3)
        # only two frames, at 0 and 120 deg: 5 (95 deg) -> 120 deg (25 off); 8 (180 deg) is 60 deg
        # from both: no frame, and the prompt says so
        two = [frames(120.0)[0], frames(120.0)[1]]
        _, s = select("of", cfg, pan_frames=two)
        m = {x["frontier"]: x for x in s.info["frames"]}
        assert sorted(m) == [3, 5] and m[5]["frame"] == 1 and m[5]["error_deg"] == pytest.approx(25.0, abs=0.01)
        prompt = srv.prompt_of(srv.generation_requests[-1]["body"])
        assert "Frontier 8: position" in prompt and "no aligned pan frame attached" in prompt.split("Frontier 8:")[1]
        assert len(srv.images_of(srv.generation_requests[-1]["body"])) == 2


# -- answers that cannot be used -------------------------------------------------------------------


@pytest.mark.parametrize("protocol", SERVERS)
@pytest.mark.parametrize("step,problem", [("bad-id", "is not in the valid list"),
                                          ("malformed", "malformed JSON"),
                                          ("slow", "timeout")])
def test_each_bad_answer_falls_back_to_the_lowest_cost_choice_with_the_reason(protocol, step, problem):
    with SERVERS[protocol]([step], slow_s=1.5) as srv:
        sel, s = select("l", llm_cfg(srv, timeout_s=0.4))
    assert s.chosen_id == 3 == s.info["nfp_id"]  # NFP: the lowest planner cost
    assert problem in s.info["fallback"]
    assert sel.counters["fallbacks"] == 1 and sel.counters["queries"] == 1
    if step == "slow":
        assert 0.35 <= s.info["latency_s"] < 1.4  # gave up at the timeout, did not wait for the answer


@pytest.mark.parametrize("protocol", SERVERS)
def test_http_503_then_success_is_retried_and_the_answer_is_used(protocol):
    with SERVERS[protocol](["503", "valid-last"]) as srv:
        _, s = select("l", llm_cfg(srv, retries=1))
        assert len(srv.generation_requests) == 2
    assert s.chosen_id == 8 and s.info["fallback"] is None and s.info["attempts"] == 2


@pytest.mark.parametrize("protocol", SERVERS)
def test_http_500_is_retried_and_the_next_answer_is_used(protocol):
    with SERVERS[protocol](["500", "500", "valid-last"]) as srv:
        _, s = select("l", llm_cfg(srv, retries=3))
        assert len(srv.generation_requests) == 3
    assert s.chosen_id == 8 and s.info["fallback"] is None and s.info["attempts"] == 3
    with SERVERS[protocol](["500"]) as srv:  # retries used up: a recorded fallback
        _, s = select("l", llm_cfg(srv, retries=1))
        assert len(srv.generation_requests) == 2
    assert s.chosen_id == 3 and s.info["fallback"] == "http: HTTP 500 from the server"


def test_on_error_fail_ends_the_run_without_the_key_in_the_message():
    with OpenAIServer(["malformed"]) as srv:
        with pytest.raises(OpalRunError, match="malformed JSON") as exc:
            select("l", llm_cfg(srv, on_error="fail"))
    assert KEY not in str(exc.value)


def test_answers_parse_from_code_fences_and_surrounding_text():
    ids = [3, 5, 8]
    assert parse_answer('```json\n{"selected_frontier_id": 5, "confidence": 0.7, "reasoning": "r"}\n```', ids).chosen_id == 5
    a = parse_answer('Sure! {"selected_frontier_id": "8", "confidence": 0.9, "reasoning": "x"} Hope it helps', ids)
    assert (a.chosen_id, a.confidence, a.reasoning) == (8, 0.9, "x")
    assert parse_answer('{"selected_frontier_id": 3.0}', ids).chosen_id == 3
    assert "not in the valid list" in parse_answer('{"selected_frontier_id": 4}', ids).problem
    assert "malformed" in parse_answer("frontier 3", ids).problem
    assert "no selected_frontier_id" in parse_answer('{"id": 3}', ids).problem
    assert "is not an id" in parse_answer('{"selected_frontier_id": true}', ids).problem


# -- the cache -----------------------------------------------------------------------------------


@pytest.mark.parametrize("protocol", SERVERS)
def test_a_rerun_against_the_cache_sends_no_request_and_repeats_the_choice(protocol, tmp_path):
    cache = tmp_path / "cache"
    with SERVERS[protocol](["valid-last"]) as srv:
        cfg = llm_cfg(srv, cache_dir=str(cache))
        sel1, s1 = select("v", cfg)
        assert len(srv.generation_requests) == 1 and not s1.info["cached"]
        port = srv.port
        n_before = len(srv.requests)
        sel2, s2 = select("v", cfg)  # the server is up: still nothing is sent
        assert len(srv.requests) == n_before
    assert s2.chosen_id == s1.chosen_id == 8 and s2.info["cached"]
    assert s2.info["latency_s"] == pytest.approx(s1.info["latency_s"], abs=1e-4)
    assert sel2.take_charged_compute_s() == pytest.approx(s1.info["latency_s"], abs=1e-4)
    assert sel2.take_charged_compute_s() == 0.0  # taken once
    # no server at all, and no key: the replay needs neither
    cfg = replace(cfg, llm=replace(cfg.llm, base_url=f"http://127.0.0.1:{port}"))
    os.environ.pop("OPAL_TEST_KEY")
    said = []
    client = open_client(cfg.llm, say=said.append)
    s3 = LanguageModelSelector("v", client=client).select(CANDIDATES, context(cfg))
    assert s3.chosen_id == 8 and s3.info["cached"] and "from the cache" in said[0]
    # the cache holds no answer of another model: that is no replay, and without key or server
    # it stops before the mission (a mistyped model would otherwise fall back at every query)
    cfg = replace(cfg, llm=replace(cfg.llm, model="other-model"))
    with pytest.raises(OpalInputError, match="OPAL_TEST_KEY is not set"):
        open_client(cfg.llm)
    assert not any(KEY in p.read_text() for p in cache.rglob("*.json"))


@pytest.mark.parametrize("step", ["slow", "503", "429"])
def test_a_transient_failure_is_not_cached_and_a_rerun_asks_again(tmp_path, step):
    cache = tmp_path / "c"
    with OpenAIServer([step, "valid-last"], slow_s=1.0) as srv:
        cfg = llm_cfg(srv, timeout_s=0.3, retries=0, cache_dir=str(cache))
        _, s1 = select("l", cfg)
        assert s1.chosen_id == 3 and s1.info["fallback"].startswith("timeout" if step == "slow" else "http")
        assert list(cache.glob("*/*.json")) == []  # nothing stored
        _, s2 = select("l", cfg)  # the rerun asks again and gets the model's answer, stored
        _, s3 = select("l", cfg)  # ... which a third run replays
        assert len(srv.generation_requests) == 2
    assert (s2.chosen_id, s2.info["fallback"], s2.info["cached"]) == (8, None, False)
    assert (s3.chosen_id, s3.info["cached"]) == (8, True) and len(list(cache.glob("*/*.json"))) == 1


@pytest.mark.parametrize("protocol", SERVERS)
def test_a_permanent_error_is_cached_so_that_the_replay_takes_the_same_fallback(protocol, tmp_path):
    with SERVERS[protocol](["400", "valid-last"]) as srv:
        cfg = llm_cfg(srv, cache_dir=str(tmp_path / "c"))
        _, s1 = select("l", cfg)
        _, s2 = select("l", cfg)
        assert len(srv.generation_requests) == 1  # a 400 is not retried, and is the server's answer
    assert s1.info["fallback"] == "http: HTTP 400 from the server" == s2.info["fallback"]
    assert s2.chosen_id == s1.chosen_id == 3 and s2.info["cached"]


def test_the_cache_key_covers_model_prompt_and_image_bytes():
    from opal_explore.llm.cache import cache_key

    base = ModelRequest(("prompt", b"\x89PNG-a"))
    k = cache_key("m", base)
    assert k == cache_key("m", ModelRequest(("prompt", b"\x89PNG-a")))
    assert k != cache_key("m2", base)
    assert k != cache_key("m", ModelRequest(("prompt!", b"\x89PNG-a")))
    assert k != cache_key("m", ModelRequest(("prompt", b"\x89PNG-b")))
    assert k != cache_key("m", ModelRequest(("prompt", b"\x89PNG-a"), temperature=0.5))


# -- bad input before the mission ------------------------------------------------------------------


def test_a_missing_key_or_an_unreachable_server_is_one_line_of_bad_input(monkeypatch):
    monkeypatch.delenv("OPAL_TEST_KEY")
    cfg = LlmConfig(provider="openai", model="m", base_url="http://127.0.0.1:9/v1", api_key_env="OPAL_TEST_KEY")
    with pytest.raises(OpalInputError, match="OPAL_TEST_KEY is not set"):
        open_client(cfg)
    monkeypatch.delenv("GEMINI_API_KEY", raising=False)
    with pytest.raises(OpalInputError, match="GEMINI_API_KEY is not set"):
        open_client(LlmConfig())
    for provider in ("openai", "gemini"):
        # no key variable named and a server of one's own: no key needed, but it must answer
        with pytest.raises(OpalInputError, match=r"cannot reach the model server at http://127.0.0.1:9"):
            open_client(LlmConfig(provider=provider, base_url="http://127.0.0.1:9", timeout_s=2))


@pytest.mark.parametrize("protocol", SERVERS)
def test_a_mistyped_model_is_one_line_of_bad_input_before_any_query(protocol):
    with SERVERS[protocol](["valid"]) as srv:
        cfg = llm_cfg(srv).llm
        with pytest.raises(OpalInputError, match=r"has no model 'fake-modle'.*check --llm-model") as exc:
            open_client(replace(cfg, model="fake-modle"))
        assert srv.generation_requests == []  # Gemini's lookup 404 is confirmed by a probe
        assert len(srv.probe_requests) == (1 if protocol == "gemini" else 0)
        open_client(cfg)  # the right name passes
    assert "\n" not in str(exc.value)
    if protocol == "openai":  # the list says what the server has
        assert "it lists fake, fake-model, fake-vlm, gemini-fake" in str(exc.value)


def test_listed_names_match_ollamas_latest_tag_and_geminis_models_prefix():
    from opal_explore.llm.base import model_listed

    assert model_listed("qwen2.5vl", ["qwen2.5vl:latest", "llava:7b"])
    assert model_listed("qwen2.5vl:latest", ["qwen2.5vl"]) and model_listed("gemini-x", ["models/gemini-x"])
    assert not model_listed("llava", ["llava:7b"]) and not model_listed("qwen", ["qwen2.5vl:latest"])


@pytest.mark.parametrize("protocol", SERVERS)
def test_a_server_that_cannot_list_models_gets_a_one_token_probe(protocol):
    said: list[str] = []
    with SERVERS[protocol](["valid-last"], list_models=False) as srv:
        open_client(llm_cfg(srv).llm, say=said.append)
        (probe,) = srv.probe_requests
        assert srv.generation_requests == []
    body = probe["body"]
    assert (body["max_tokens"] if protocol == "openai" else body["generationConfig"]["maxOutputTokens"]) == 1
    assert len(said) == 1 and "lists no models; a one-token probe of 'fake-model' was answered" in said[0]

    with SERVERS[protocol](["valid"], list_models=False, models=("another",)) as srv:
        with pytest.raises(OpalInputError, match=r"has no model 'fake-model' \(a lookup and a one-token probe"):
            open_client(llm_cfg(srv).llm)

    class Refusing(SERVERS[protocol]):
        def _generate(self, h, body):
            self._send(h, 400, {"error": {"code": 400, "message": "bad request", "status": "INVALID_ARGUMENT"}})

    with Refusing(["valid"], list_models=False) as srv:
        with pytest.raises(OpalInputError, match=r"refused a probe of model 'fake-model' \(HTTP 400\)"):
            open_client(llm_cfg(srv).llm)


def test_a_server_failing_the_model_lookup_is_retried_then_bad_input():
    class Flaky(OpenAIServer):
        lookups = 0

        def _probe(self, h):
            Flaky.lookups += 1
            if Flaky.lookups == 1:
                self._send(h, 503, {"error": {"message": "loading"}})
            else:
                super()._probe(h)

    with Flaky(["valid"]) as srv:
        open_client(llm_cfg(srv, retries=1).llm)  # a 503, then the list
    assert Flaky.lookups == 2

    class Down(OpenAIServer):
        def _probe(self, h):
            self._send(h, 503, {"error": {"message": "loading"}})

    with Down(["valid"]) as srv:
        with pytest.raises(OpalInputError, match=r"failed the model lookup \(HTTP 503 from the server, 2 attempts\): try again later"):
            open_client(llm_cfg(srv, retries=1).llm)


def test_a_server_refusing_the_key_is_bad_input(monkeypatch):
    class Refusing(OpenAIServer):
        def _probe(self, h):
            self._send(h, 401, {"error": {"message": f"bad key {h.headers.get('Authorization')}"}})

    with Refusing(["valid"]) as srv:
        with pytest.raises(OpalInputError, match=r"refused the API key \(HTTP 401\)") as exc:
            open_client(llm_cfg(srv).llm)
    assert KEY not in str(exc.value)


def test_a_missing_sdk_names_the_extra(monkeypatch):
    import builtins

    real = builtins.__import__

    def no_openai(name, *a, **kw):
        if name == "openai" or name.startswith("openai."):
            raise ImportError("No module named 'openai'")
        return real(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", no_openai)
    with pytest.raises(OpalInputError, match=r"opal-explore\[llm\]"):
        open_client(LlmConfig(provider="openai", base_url="http://127.0.0.1:9"))


# -- prompt and slab ------------------------------------------------------------------------------


def test_the_prompt_has_the_structure_of_fig_4():
    lines = [FrontierLine(17, (1.0, 2.0, 1.2), 4.321, 0.88), FrontierLine(22, (-1, 0.5, 1.0), 1.94, None)]
    text = prompt_text("v", (0.5, 0.25, 1.0), lines)
    heads = ["Prompt header", "Task", "Guidance", "Current state data", "Robot current position is",
             "Available frontiers include", "Constraints and output format", "Respond with a JSON object"]
    pos = [text.index(h) for h in heads]
    assert pos == sorted(pos)
    assert "Robot current position is x: 0.50, y: 0.25, z: 1.00" in text
    assert ("Frontier 17: position is x: 1.00, y: 2.00, z: 1.20; planner cost is 4.32; directional "
            "alignment score of attached pan frame is 0.88") in text
    assert "Frontier 22: position is x: -1.00, y: 0.50, z: 1.00; planner cost is 1.94; no aligned pan frame attached" in text
    assert "Valid frontier IDs for this request are [17, 22]." in text
    assert '"selected_frontier_id": <int>' in text and '"confidence"' in text and '"reasoning"' in text


def test_the_map_slab_draws_free_occupied_trace_pose_frontiers_and_decision_points():
    omap = FakeMap()
    s = omap.state.reshape(GRID.shape)
    s[:, :, 5:15] = 1  # free around the drone's height
    s[GRID.index_of([[2.0, 0, 1]])[0][0], :, 5:15] = 2  # a wall along y at x = 2 m
    lo, hi = GRID.index_of([[4.0, -5.0, 0.0], [5.0, -4.0, 0.0]])
    s[lo[0]:hi[0], lo[1]:hi[1], :] = 0  # an unknown square metre at x 4-5 m, y -5 to -4 m
    tree = SelectionTree()
    tree.add_branch((-3.0, 3.0, 1.0), {3: CANDIDATES[1].frontier.cells}, 3)  # overlaps frontier 3: active
    tree.add_branch((-3.0, -3.0, 1.0), {99: np.array([7], np.int64)}, 99)  # nothing open: exhausted
    cand = {e.id: (e.frontier.average, e.frontier.cells) for e in CANDIDATES}
    from opal_explore.decision.llm_selector import decision_points

    pts = decision_points(tree, FakeFinder([e.frontier for e in CANDIDATES]))
    assert [a for _, a in pts] == [True, False]
    img, view = topdown.map_slab(GRID, omap.state, (0.0, 0.0, 1.0), 0.0, size_m=12.0, px=480, band_m=0.5,
                                 trace=[(-4.0, -0.5, 1.0), (-1.0, -0.5, 1.0)], candidates=cand,
                                 decision_points=pts)

    def at(xy):
        c, r = view.to_pixel(xy)[0]
        return tuple(int(v) for v in img[int(r), int(c)])

    assert at((0.0, 0.0)) == topdown.SLAB_POSE
    assert at((-1.0, 4.0)) == topdown.SLAB_FREE
    assert at((2.05, -4.0)) == topdown.SLAB_OCCUPIED
    assert at((-2.5, -0.5)) == topdown.SLAB_TRACE
    assert at((3.0, 0.0)) == topdown.SLAB_FRONTIER  # frontier 3's average
    assert at((-3.0, 3.0)) == topdown.SLAB_ACTIVE and at((-3.0, -3.0)) == topdown.SLAB_EXHAUSTED
    assert at((4.5, -4.5)) == topdown.SLAB_UNKNOWN and at((5.9, 5.9)) == topdown.SLAB_FREE
    # north up: +y is towards row 0
    assert view.to_pixel((0.0, 5.0))[0][1] < view.to_pixel((0.0, -5.0))[0][1]


def test_a_long_model_list_names_the_closest_models():
    many = tuple(f"model-{i:02d}" for i in range(20)) + ("fake-model",)
    with OpenAIServer(["valid"], models=many) as srv:
        cfg = llm_cfg(srv).llm
        with pytest.raises(OpalInputError, match=r"\(it lists 21 models; the closest: fake-model\): check"):
            open_client(replace(cfg, model="fake-modle"))


def test_a_transient_failure_stored_by_an_older_version_is_asked_again(tmp_path):
    import json

    from opal_explore.llm.cache import CACHE_VERSION, CachedClient

    cache = tmp_path / "c"
    with OpenAIServer(["valid-last"]) as srv:
        cfg = llm_cfg(srv, cache_dir=str(cache))
        req, _, _ = LanguageModelSelector("l").build_request(CANDIDATES, context(cfg))
        path = CachedClient(None, cache, model="fake-model", provider="openai").path(cache_key("fake-model", req))
        path.parent.mkdir(parents=True)
        path.write_text(json.dumps({"version": CACHE_VERSION, "model": "fake-model", "provider": "openai",
                                    "error": {"kind": "timeout", "message": "no answer within 30 s",
                                              "status": None}, "latency_s": 30.0, "attempts": 1}))
        # offline (no key, the cache holds the model's entry): the stored failure is replayed
        os.environ.pop("OPAL_TEST_KEY")
        s0 = LanguageModelSelector("l", client=open_client(cfg.llm)).select(CANDIDATES, context(cfg))
        assert s0.info["fallback"].startswith("timeout") and s0.info["cached"] and srv.generation_requests == []
        os.environ["OPAL_TEST_KEY"] = KEY
        _, s1 = select("l", cfg)  # a client: asked again, and the answer replaces the failure
        assert len(srv.generation_requests) == 1
    assert (s1.chosen_id, s1.info["fallback"], s1.info["cached"]) == (8, None, False)
    assert "text" in json.loads(path.read_text())
