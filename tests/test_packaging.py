"""What a wheel install needs: the version, the package data, the licence and citation files."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

import opal_explore
from opal_explore.cli import main

REPO = Path(__file__).resolve().parents[1]
tomllib = pytest.importorskip("tomllib", reason="tomllib: Python 3.11+")


def test_version_flag_prints_the_package_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"opal {opal_explore.__version__} (opal_explore)"


def test_the_experiments_ship_inside_the_package():
    folder = Path(opal_explore.__file__).parent / "data" / "experiments"
    names = sorted(p.stem for p in folder.glob("*.yaml"))
    assert names == ["eden-vs-nfp10", "lm-vs-geometric", "pan-policies", "radius-sweep"]
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert "data/experiments/*.yaml" in pyproject["tool"]["setuptools"]["package-data"]["opal_explore"]


def test_licence_and_citation_agree_with_pyproject():
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert pyproject["project"]["license"] == "MIT"
    licence = (REPO / "LICENSE").read_text()
    assert licence.startswith("MIT License") and "Copyright (c) 2026 the opal_explore developers" in licence
    cff = yaml.safe_load((REPO / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["license"] == "MIT"
    assert cff["version"] == opal_explore.__version__
    paper = cff["preferred-citation"]
    assert paper["title"].startswith("OPAL: Omnidirectional Path-efficient Aerial 3D expLoration")
    assert [a["family-names"] for a in paper["authors"]] == ["Chappidi", "Zakhor"]
