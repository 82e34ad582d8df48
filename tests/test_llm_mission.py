"""Short missions with the language-model selectors and a researcher's own selector: office-small,
cut after a few decisions, against loopback servers started here."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from llm_servers import GeminiServer, OpenAIServer
from opal_explore.cli import main
from opal_explore.config import make_config
from opal_explore.decision.selectors import Selection, Selector
from opal_explore.evaluation.run import explore
from opal_explore.strategies.registry import load_selector

KEY = "sk-mission-SECRET-9876"


class HighestCostSelector(Selector):
    """A researcher's selector, defined here: the most expensive candidate (ties: highest id)."""

    name = "highest-cost"

    def select(self, candidates, context):
        assert context["belief"].pose is not None and "tree" in context
        best = max(candidates, key=lambda e: (e.cost, e.id))
        return Selection(best.id, info={"costs": [round(e.cost, 3) for e in candidates]})


def all_text(folder: Path) -> str:
    return "\n".join(p.read_bytes().decode("latin-1") for p in folder.rglob("*") if p.is_file())


def test_every_kind_of_bad_answer_is_a_recorded_fallback_and_the_run_finishes(office_small, tmp_path,
                                                                               monkeypatch):
    monkeypatch.setenv("OPAL_TEST_KEY", KEY)
    script = ["valid-last", "bad-id", "malformed", "500", "valid-last", "slow", "valid-last"]
    with GeminiServer(script, slow_s=1.2) as srv:
        cfg = make_config(sets=["llm.provider=gemini", "llm.model=gemini-fake", f"llm.base_url={srv.base_url}",
                                "llm.api_key_env=OPAL_TEST_KEY", "llm.timeout_s=0.5", "llm.backoff_s=0.01",
                                "sim.max_decisions=12"])
        out = tmp_path / "run"
        r = explore(office_small, "opal-v@3.5", cfg, start_index=0, out=out)
    m = r.metrics.to_dict()
    asked = [d for d in r.decisions if d.get("selector") == "llm-v"]
    assert m["finished_reason"] == "decision_limit" and len(asked) == m["llm_queries"] >= 5
    reasons = [d["selector_info"]["fallback"] for d in asked]
    assert reasons[0] is None and "is not in the valid list" in reasons[1]
    assert reasons[2].startswith("malformed JSON") and reasons[3] is None  # 500, retried: answered
    assert reasons[4].startswith("timeout")
    assert asked[3]["selector_info"]["attempts"] == 2
    assert m["llm_fallbacks"] == sum(x is not None for x in reasons) == 3
    for d in asked:
        info = d["selector_info"]
        if info["fallback"] is None:  # the model's choice: the highest valid id
            assert d["chosen_id"] == max(info["valid_ids"])
        else:  # the NFP choice
            assert d["chosen_id"] == info["nfp_id"] == d["vicinity_ids"][0]
    assert m["llm_provider"] == "gemini" and m["llm_model"] == "gemini-fake"
    assert m["llm_prompt_tokens"] == 200 * sum(d["selector_info"]["prompt_tokens"] is not None for d in asked)
    assert m["time_compute_s"] >= m["llm_latency_s"] >= 0.5  # the timeout's wait is compute time
    # the evidence of each query: prompt, slab, frames, answer
    ev = out / "evidence"
    assert sorted(p.name for p in ev.iterdir()) == [f"query-{i:04d}" for i in range(len(asked))]
    for d in asked:
        folder = out / d["selector_info"]["evidence"]
        names = {p.name for p in folder.iterdir()}
        assert {"prompt.txt", "answer.json", "slab.png"} <= names
        assert names - {"prompt.txt", "answer.json"} == set(d["selector_info"]["images"])
        assert len(d["selector_info"]["images"]) == 1 + len(d["selector_info"]["frames"])
        assert json.loads((folder / "answer.json").read_text())["chosen_id"] == d["chosen_id"]
    assert json.loads((out / "metrics.json").read_text())["llm_fallbacks"] == 3
    assert m["llm_fallback_share"] == round(3 / m["llm_queries"], 4) and m["llm_fallback_flag"] is True
    assert KEY not in all_text(out)


def test_a_rerun_from_the_cache_replays_every_choice_with_no_server(office_small, tmp_path, capsys):
    cache = tmp_path / "cache"
    args = ["explore", "--scene", "office-small", "--method", "opal-l@3.5", "--quiet", "--llm-provider", "openai",
            "--llm-model", "fake", "--llm-cache", str(cache), "--set", "sim.max_decisions=10"]
    with OpenAIServer(["valid-last"]) as srv:
        assert main([*args, "--llm-base-url", srv.base_url, "--out", str(tmp_path / "a")]) == 0
        sent = len(srv.generation_requests)
        port = srv.port
    assert sent >= 2
    # the server is gone: the rerun answers from the cache and sends nothing
    assert main([*args, "--llm-base-url", f"http://127.0.0.1:{port}/v1", "--out", str(tmp_path / "b")]) == 0
    a, b = ([json.loads(x) for x in (tmp_path / r / "decisions.jsonl").read_text().splitlines()] for r in "ab")
    assert [d["chosen_id"] for d in a] == [d["chosen_id"] for d in b]
    ma, mb = (json.loads((tmp_path / r / "metrics.json").read_text()) for r in "ab")
    assert (ma["distance_m"], ma["coverage_pct"]) == (mb["distance_m"], mb["coverage_pct"])
    assert mb["llm_cache_hits"] == mb["llm_queries"] == ma["llm_queries"] == sent and ma["llm_cache_hits"] == 0
    assert mb["llm_latency_s"] == pytest.approx(ma["llm_latency_s"], abs=1e-3)
    assert mb["time_compute_s"] >= mb["llm_latency_s"]  # replayed latency is still compute time
    out = capsys.readouterr()
    assert "answering from the cache" not in out.err  # the cache was full: nothing to say
    assert f"{sent} queries ({sent} from the cache)" in out.out


def test_bad_model_settings_stop_explore_before_the_mission_in_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("NO_SUCH_KEY_VAR", raising=False)
    base = ["explore", "--scene", "office-small", "--method", "opal-of@3.5", "--out", str(tmp_path / "x")]
    assert main([*base, "--llm-api-key-env", "NO_SUCH_KEY_VAR"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "NO_SUCH_KEY_VAR is not set" in err[0]
    assert main([*base, "--llm-provider", "openai", "--llm-base-url", "http://127.0.0.1:9/v1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot reach the model server at http://127.0.0.1:9/v1" in err[0]
    with OpenAIServer(["valid"]) as srv:  # a mistyped model: one line, before the mission
        assert main([*base, "--llm-provider", "openai", "--llm-base-url", srv.base_url,
                     "--llm-model", "fake-vml"]) == 2
        assert srv.generation_requests == []
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"the model server at {srv.base_url} has no model 'fake-vml'" in err[0]
    assert main([*base, "--selector", "test_llm_mission:HighestCostSelector"]) == 2
    assert "--selector replaces the local selector of opal-nf@R or opal-nfp@R" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_a_researchers_selector_from_a_module_path_chooses_at_every_branch_point(office_small, tmp_path):
    cfg = make_config(sets=["sim.max_decisions=8"])
    r = explore(office_small, "opal-nfp@10", cfg, start_index=0, out=tmp_path / "mine",
                selector="test_llm_mission:HighestCostSelector")
    branch = [d for d in r.decisions if d.get("selector") == "highest-cost"]
    assert branch, "no branch point in the first decisions"
    for d in branch:
        costs = {f["id"]: f["cost"] for f in d["frontiers"]}
        assert d["chosen_id"] == max(d["vicinity_ids"], key=lambda i: (costs[i], i))
        assert len(d["selector_info"]["costs"]) == len(d["vicinity_ids"])  # the same candidates as NFP's
    assert r.metrics.strategy["selector"] == "test_llm_mission:HighestCostSelector"
    assert r.metrics.method == "opal-nfp@10" and r.metrics.llm_queries == 0


def test_a_selector_from_an_entry_point_and_bad_selector_names(tmp_path, monkeypatch):
    dist = tmp_path / "my_selectors-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: my-selectors\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[opal_explore.selectors]\nhighest = test_llm_mission:HighestCostSelector\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert isinstance(load_selector("highest"), HighestCostSelector)
    from opal_explore.errors import OpalInputError

    with pytest.raises(OpalInputError, match="installed: highest"):
        load_selector("nope")
    with pytest.raises(OpalInputError, match="cannot import module"):
        load_selector("no_such_module_xyz:Sel")
    with pytest.raises(OpalInputError, match="has no 'Missing'"):
        load_selector("test_llm_mission:Missing")
    with pytest.raises(OpalInputError, match="no select"):
        load_selector("json:JSONDecodeError.__doc__")


def test_on_error_fail_ends_the_run_with_exit_1_and_one_line(tmp_path, capsys):
    with OpenAIServer(["malformed"]) as srv:
        code = main(["explore", "--scene", "office-small", "--method", "opal-l@3.5", "--quiet",
                     "--llm-provider", "openai", "--llm-base-url", srv.base_url, "--llm-model", "fake",
                     "--llm-on-error", "fail",
                     "--out", str(tmp_path / "f")])
        assert len(srv.generation_requests) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and err[0].startswith("opal: run failed: model query 0 failed (malformed JSON")
    assert not (tmp_path / "f").exists()


def test_a_run_whose_answers_mostly_fall_back_says_so_at_its_end(tmp_path, capsys):
    with OpenAIServer(["valid-last", "bad-id"]) as srv:  # one answer, then ids outside the list
        code = main(["explore", "--scene", "office-small", "--method", "opal-of@3.5", "--quiet",
                     "--llm-provider", "openai", "--llm-base-url", srv.base_url, "--llm-model", "fake",
                     "--set", "sim.max_decisions=10", "--out", str(tmp_path / "r")])
    assert code == 0
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert m["llm_queries"] >= 2 and m["llm_fallbacks"] == m["llm_queries"] - 1
    assert m["llm_fallback_share"] == round(m["llm_fallbacks"] / m["llm_queries"], 4) > 0.1
    assert m["llm_fallback_flag"] is True
    lines = [x for x in capsys.readouterr().out.splitlines() if "fell back to the NFP choice" in x]
    assert lines == [f"  warning    {100 * m['llm_fallback_share']:.0f}% of the model's answers fell back to "
                     f"the NFP choice ({m['llm_fallbacks']} of {m['llm_queries']}, above 10%): reasons in "
                     "decisions.jsonl selector_info.fallback"]


class FrameReadingSelector(Selector):
    """A researcher's selector that asks for the pan frames: the candidate whose frame (nearest in
    yaw to its bearing) sees farthest, by median depth; what it saw is kept in ``seen``."""

    name = "deepest-view"
    wants_pan_frames = True
    seen: list[dict] = []  # the registry creates the instance: the test reads the class

    def select(self, candidates, context):
        import math

        import numpy as np

        frames, pose = context.pan_frames, context.belief.pose
        assert context.r_v_m == 10.0 and context.tree is not None

        def depth_toward(e) -> float:
            dx, dy = e.frontier.average[0] - pose.x, e.frontier.average[1] - pose.y
            bearing = math.atan2(dy, dx)
            f = min(frames, key=lambda f: abs(math.remainder(f.yaw - bearing, 2 * math.pi)))
            hit = f.depth[f.depth > 0]
            return float(np.median(hit)) if hit.size else context.belief.cfg.camera.max_range_m

        best = max(candidates, key=lambda e: (round(depth_toward(e), 1), e.cost, e.id))
        FrameReadingSelector.seen.append({
            "pose_yaw": pose.yaw, "yaws": [f.yaw for f in frames], "images": [f.image for f in frames],
            "depths": [f.depth for f in frames], "chosen": best.id, "nfp": candidates[0].id})
        return Selection(best.id, info={"depth_toward": {e.id: round(depth_toward(e), 2) for e in candidates}})


class OutsideVSelector(Selector):
    """Answers with an id that is never in V, and every second time with a bare id (no Selection)."""

    name = "outside"
    calls = 0

    def select(self, candidates, context):
        OutsideVSelector.calls += 1
        if OutsideVSelector.calls % 2 == 0:
            return candidates[-1].id
        return Selection(max(e.id for e in candidates) + 1000)


def test_a_selector_that_wants_pan_frames_gets_rgb_and_depth_and_its_choice_is_flown(tmp_path, capsys):
    import math

    import numpy as np

    FrameReadingSelector.seen = []
    out = tmp_path / "frames"
    assert main(["explore", "--scene", "office-small", "--method", "opal-nfp@10", "--quiet", "--out", str(out),
                 "--selector", "test_llm_mission:FrameReadingSelector", "--set", "sim.max_decisions=8"]) == 0
    cfg = make_config()
    cam = cfg.camera
    decisions = [json.loads(x) for x in (out / "decisions.jsonl").read_text().splitlines()]
    branch = [d for d in decisions if d.get("selector") == "deepest-view"]
    seen = FrameReadingSelector.seen
    assert branch and len(seen) == len(branch)
    step = math.radians(cfg.opal.pan_rgb_step_deg)
    for d, s in zip(branch, seen, strict=True):
        assert d["pan"] is True
        # twelve frames, 30 degrees apart from the pose the decision was taken at
        assert len(s["yaws"]) == round(2 * math.pi / step) == 12
        assert math.remainder(s["pose_yaw"] - d["pose"][3], 2 * math.pi) == pytest.approx(0.0, abs=1e-4)
        for k, yaw in enumerate(s["yaws"]):
            assert math.remainder(yaw - s["pose_yaw"] - k * step, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        for img, depth in zip(s["images"], s["depths"], strict=True):
            assert img.shape == (cam.rgb_height_px, cam.rgb_width_px, 3) and img.dtype == np.uint8
            assert depth.shape == (cam.height_px, cam.width_px) and depth.dtype == np.float32
            assert np.isfinite(depth).all() and depth.min() >= 0.0 and depth.max() <= cam.max_range_m + 1e-3
        hits = np.concatenate([x[x > 0] for x in s["depths"]])
        assert hits.size > 0 and hits.min() >= cam.min_range_m - 1e-3  # the office's walls, in range
        # its choice was flown: recorded as chosen, and the planned path ends at that frontier's viewpoint
        assert d["chosen_id"] == s["chosen"] and "selector_fallback" not in d
        vp = next(f["viewpoint"] for f in d["frontiers"] if f["id"] == s["chosen"])
        assert np.allclose(d["plan"][-1], vp[:3], atol=1e-3)
    assert any(s["chosen"] != s["nfp"] for s in seen), "never another choice than NFP's: not a test"
    m = json.loads((out / "metrics.json").read_text())
    assert m["selector_answers_outside_v"] == 0 and m["strategy"]["selector"] == "test_llm_mission:FrameReadingSelector"
    assert "answered outside V" not in capsys.readouterr().out


def test_answers_outside_v_fall_back_to_the_lowest_cost_and_are_counted(tmp_path, capsys):
    out = tmp_path / "outside"
    OutsideVSelector.calls = 0
    assert main(["explore", "--scene", "office-small", "--method", "opal-nf@10", "--quiet", "--out", str(out),
                 "--selector", "test_llm_mission:OutsideVSelector", "--set", "sim.max_decisions=8"]) == 0
    decisions = [json.loads(x) for x in (out / "decisions.jsonl").read_text().splitlines()]
    branch = [d for d in decisions if d.get("selector") == "outside"]
    assert branch
    for i, d in enumerate(branch):
        assert d["selector_fallback"] == (f"id {max(d['vicinity_ids']) + 1000} not in V" if i % 2 == 0
                                          else f"answer {d['vicinity_ids'][-1]} is no Selection")
        assert d["chosen_id"] == d["vicinity_ids"][0]  # the lowest cost
    m = json.loads((out / "metrics.json").read_text())
    assert m["selector_answers_outside_v"] == len(branch) >= 2  # both kinds of answer
    assert m["strategy"]["selector_answers_outside_v"] == len(branch)
    assert (f"  warning    the selector answered outside V {len(branch)} times (the lowest cost was flown "
            "instead; decisions.jsonl selector_fallback)") in capsys.readouterr().out.splitlines()


def _model_run(office_small, tmp_path, monkeypatch, *sets):
    monkeypatch.setenv("OPAL_TEST_KEY", KEY)
    with GeminiServer(["valid-last"]) as srv:
        cfg = make_config(sets=["llm.provider=gemini", "llm.model=gemini-fake", f"llm.base_url={srv.base_url}",
                                "llm.api_key_env=OPAL_TEST_KEY", "llm.backoff_s=0.01", "sim.max_decisions=12", *sets])
        out = tmp_path / "run"
        r = explore(office_small, "opal-v@3.5", cfg, start_index=0, out=out)
    return r, out, [d for d in r.decisions if d.get("selector") == "llm-v"]


def test_the_model_gets_the_spinning_mount_s_frames_with_no_pan(office_small, tmp_path, monkeypatch):
    """In flight (no pan), the mount's last turn gives every candidate its frame (30 degrees apart,
    matched within 45), attached to the query as images."""
    r, out, asked = _model_run(office_small, tmp_path, monkeypatch, "sensor.kind=spinning", "opal.pan_policy=in-flight")
    assert asked and all(not d["pan"] and d["pan_sweep"]["sensor"] == "spinning" for d in asked)
    for d in asked:
        info = d["selector_info"]
        assert info["fallback"] is None and d["chosen_id"] == max(info["valid_ids"])
        assert sorted(f["frontier"] for f in info["frames"]) == sorted(info["valid_ids"])  # a frame for each
        assert all(f["error_deg"] <= 15.0 + 1e-6 for f in info["frames"])
        assert len(info["images"]) == 1 + len(info["frames"])
        names = {p.name for p in (out / info["evidence"]).iterdir()}
        assert {f"frame-frontier-{i}.png" for i in info["valid_ids"]} <= names
    assert r.metrics.to_dict()["sensor"]["rgb"] == "mount camera"


def test_the_model_gets_the_lidar_s_body_camera_frame(office_small, tmp_path, monkeypatch):
    """With the LiDAR no pan turns the body: the body camera's one frame, along the body's yaw,
    shown for the candidates within 45 degrees of it."""
    r, _, asked = _model_run(office_small, tmp_path, monkeypatch, "sensor.kind=lidar")
    assert asked and all(d["pan_sweep"]["sensor"] == "lidar" for d in asked)
    import math
    for d in asked:
        info = d["selector_info"]
        assert all(abs(math.remainder(math.radians(f["yaw_deg"]) - d["pose"][3], 2 * math.pi)) < 1e-3
                   and f["frame"] == 0 for f in info["frames"])
        assert len(info["images"]) == 1 + len(info["frames"])
    assert any(d["selector_info"]["frames"] for d in asked), "no candidate ahead: not a test"
    assert r.metrics.to_dict()["sensor"]["rgb"] == "body camera"


def test_a_model_selector_on_a_camera_less_lidar_is_one_line_and_exit_2(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["explore", "--scene", "office-small", "--method", "opal-v@3.5", "--set", "sensor.kind=lidar",
                 "--set", "sensor.lidar_body_camera=false", "--out", str(out), "--quiet"])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln]
    assert code == 2 and len(err) == 1 and "reads RGB frames" in err[0] and "carries no camera" in err[0]
    assert not out.exists()
