"""``opal bench`` bad input: one line, exit 2, and existing results left as they were.
Plus the built-in experiments: they load, and list the paper's methods."""

from __future__ import annotations

from pathlib import Path

import pytest

from opal_explore.cli import main
from opal_explore.errors import OpalInputError
from opal_explore.evaluation.experiments import experiment_names, load_experiment
from opal_explore.evaluation.store import N_STARTS
from opal_explore.strategies.registry import make_strategy
from opal_explore.world import builtin_names

REPO = Path(__file__).resolve().parents[1]


def bench(args, capsys) -> tuple[int, list[str]]:
    code = main(["bench", "--quiet", *args])
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if ln]
    return code, err


@pytest.mark.parametrize(("args", "needle"), [
    (["--experiment", "radius-swep"], "unknown experiment 'radius-swep'"),
    (["--scenes", "office-tiny", "--methods", "opal-nfp@10"], "office-tiny"),
    (["--scenes", "office-small", "--methods", "opal-nfp@10,opal-zz@3"], "unknown method 'opal-zz@3'"),
    (["--scenes", "office-small", "--methods", "opal-nfp@10,opal-v@3.5"], "opal-v@3.5 (no API key"),
    (["--scenes", "office-small", "--methods", "opal-nfp@10", "--runs", "0"], "--runs 0"),
    (["--scenes", "office-small"], "--scenes and --methods"),
    (["--experiment", "lm-vs-geometric"], "opal-v@3.5, opal-of@3.5, opal-l@3.5 (no API key for provider "
                                          "gemini: the environment variable GEMINI_API_KEY is not set"),
    (["--experiment", "lm-vs-geometric", "--llm-provider", "openai", "--llm-base-url", "http://127.0.0.1:9/v1"],
     "(cannot reach the model server at http://127.0.0.1:9/v1"),
    (["--scenes", "office-small", "--methods", "opal-nfp@10", "--set", "vehicle.v_max=2"], "vehicle.v_max"),
])
def test_bad_bench_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, monkeypatch, args, needle):
    monkeypatch.delenv("GEMINI_API_KEY", raising=False)
    out = tmp_path / "out"
    code, err = bench([*args, "--out", str(out)], capsys)
    assert code == 2 and len(err) == 1 and err[0].startswith("opal: error:") and needle in err[0], err
    assert not out.exists()


def test_an_output_folder_of_another_sweep_is_refused_and_left_untouched(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "sweep.json").write_text("{\"format_version\": 1, \"scenes\": 3}")
    code, err = bench(["--scenes", "office-small", "--methods", "opal-nfp@10", "--out", str(out)], capsys)
    assert code == 2 and len(err) == 1 and "sweep.json" in err[0]
    assert [p.name for p in out.iterdir()] == ["sweep.json"]
    assert (out / "sweep.json").read_text() == "{\"format_version\": 1, \"scenes\": 3}"


def test_the_papers_three_experiments_ship_and_each_can_be_swept():
    """Each built-in experiment names its place in the paper (Fig. 5, Fig. 6, Table I; the study
    of its future work, the issue that asked for it), and a
    sweep of it can start as it is: its scenes are built-in buildings, every method builds a
    strategy, every start of a scene is flown equally often (run r flies start r mod N_STARTS),
    and its tables and figures compare against the method it names as the reference."""
    exps = [load_experiment(name) for name in experiment_names()]
    assert sorted(e.paper.rsplit(", ", 1)[-1] for e in exps) == ["Fig. 5", "Fig. 6", "Table I", "issue 20"]
    for e in exps:
        assert set(e.scenes) <= set(builtin_names()), e.name
        assert [make_strategy(m).name for m in e.methods] == list(e.methods), e.name
        assert e.runs % N_STARTS == 0 and e.reference in e.methods, e.name
    # Fig. 5 holds the decision scaffold fixed: every model selector at the radius of an NFP run
    lm = next(e for e in exps if e.paper.endswith("Fig. 5"))
    radius = {m.split("@")[1] for m in lm.methods if m.startswith(("opal-v@", "opal-of@", "opal-l@"))}
    assert len(radius) == 1 and f"opal-nfp@{radius.pop()}" in lm.methods


def test_an_experiment_file_is_checked_and_its_scene_paths_are_relative_to_it(tmp_path):
    (tmp_path / "room.yaml").write_text("name: room\n")
    good = tmp_path / "exp.yaml"
    good.write_text("name: mine\nscenes: [office-small, room.yaml]\nmethods: [nearest, opal-nfp@10]\nruns: 2\n")
    exp = load_experiment(good)
    assert exp.scenes == ("office-small", str(tmp_path / "room.yaml"))
    assert exp.methods == ("opal-nf@global", "opal-nfp@10") and exp.reference == "opal-nf@global"
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: mine\nscenes: [office-small]\nmethods: [nearest]\nrunz: 2\n")
    with pytest.raises(OpalInputError, match="unknown key 'runz'"):
        load_experiment(bad)
    bad.write_text("name: mine\nscenes: [office-small]\nmethods: [nearest]\nreference: eden\n")
    with pytest.raises(OpalInputError, match="reference 'eden' is not one of its methods"):
        load_experiment(bad)
