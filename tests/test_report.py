"""`uavloc report`: a run, a sweep and a study folder each give one self-contained, well-formed HTML page."""

from __future__ import annotations

import base64
import io
import json
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pandas as pd
import pytest
from PIL import Image

from sim import cli
from sim.output import report

VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source", "track", "wbr"}


class _StrictHTML(HTMLParser):
    """Tag balance (every non-void element closed, in order), ids, images; raises on any imbalance."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.ids: list[str] = []
        self.images: list[str] = []
        self.external: list[str] = []
        self.doctype = False

    def handle_decl(self, decl: str) -> None:
        self.doctype = self.doctype or decl.lower() == "doctype html"

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.append(a["id"])
        for k in ("src", "href"):
            v = a.get(k)
            if v is not None and not (v.startswith("data:") or v.startswith("#")):
                self.external.append(v)
        if tag == "img":
            self.images.append(a.get("src", ""))
            assert a.get("alt"), "every image has alt text"
        if tag not in VOID:
            self.stack.append(tag)

    def handle_startendtag(self, tag, attrs):
        self.handle_starttag(tag, attrs)
        if tag not in VOID:
            self.stack.pop()

    def handle_endtag(self, tag):
        assert tag not in VOID, f"end tag for void element <{tag}>"
        assert self.stack and self.stack[-1] == tag, f"</{tag}> closes {self.stack[-1:]} (open: {self.stack})"
        self.stack.pop()


def check_page(path: Path, sections: list[str]) -> _StrictHTML:
    text = path.read_text(encoding="utf-8")
    try:
        import html5lib  # a real HTML5 parser, if installed

        html5lib.HTMLParser(strict=True).parse(text)
    except ImportError:
        pass
    p = _StrictHTML()
    p.feed(text)
    p.close()
    assert p.doctype and not p.stack, p.stack
    assert len(p.ids) == len(set(p.ids)), "duplicate ids"
    for s in sections:
        assert s in p.ids, f"section {s!r} missing"
    assert not p.external, f"external references: {p.external[:3]}"
    assert p.images
    for src in p.images:
        head, b64 = src.split(",", 1)
        assert head == "data:image/png;base64"
        im = Image.open(io.BytesIO(base64.b64decode(b64, validate=True)))
        im.load()
        assert im.format == "PNG" and im.size[0] > 100 and im.size[1] > 100
    return p


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "ideal"
    assert cli.main(["run", "ideal", "--no-render", "--duration", "20", "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "thesis_orbit-20250101-000000"
    assert (
        cli.main(
            [
                "sweep",
                "thesis_orbit",
                "--grid",
                "wind.steady.speed_mps=0,3",
                "--seeds",
                "1",
                "--duration",
                "10",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    return out


RUN_SECTIONS = ["summary", "viewer", "figures", "flight", "gimbal", "prediction", "events", "scenario"]


def test_folder_kinds(run_dir, sweep_dir, tmp_path):
    assert report.folder_kind(run_dir) == "run"
    assert report.folder_kind(sweep_dir) == "sweep"
    with pytest.raises(ValueError):
        report.folder_kind(tmp_path)
    assert cli.main(["report", str(tmp_path), "--quiet"]) == 2


def test_run_report_without_scenario_yaml(run_dir, tmp_path):
    d = tmp_path / "run"
    shutil.copytree(run_dir, d)
    (d / "scenario.yaml").unlink(missing_ok=True)
    assert cli.main(["report", str(d), "--quiet", "--no-screenshot"]) == 0
    p = check_page(d / "report.html", RUN_SECTIONS)
    assert len(p.images) == 4  # estimates, convergence, flight path, gimbal/lambda (no viewer picture: said so)
    assert "no viewer picture: not taken (uavloc report --no-screenshot)" in (d / "report.html").read_text()
    text = (d / "report.html").read_text()
    assert "has no scenario.yaml" in text
    metrics = json.loads((d / "metrics.json").read_text())
    for name in metrics["estimators"]:
        assert f">{name}<" in text
    for ev in metrics["events"]:
        assert ev["text"].split(":")[0] in text


def test_run_report_with_scenario_yaml(run_dir, tmp_path):
    from sim.config.scenario import load_scenario

    d = tmp_path / "run"
    shutil.copytree(run_dir, d)
    before = {f: (d / f).read_bytes() for f in ("samples.csv", "metrics.json")}
    scn = load_scenario("ideal", ["duration_s=20"])
    report.write_scenario_yaml(scn, d)
    assert load_scenario(d / "scenario.yaml") == scn  # the YAML round-trips to the same scenario
    path = report.write_report(d, screenshot=False)
    check_page(path, RUN_SECTIONS)
    text = path.read_text()
    assert "over the scene" in text and "Monte Carlo r95" in text and "duration_s: 20" in text
    assert {f: (d / f).read_bytes() for f in before} == before  # the report changes no results


def test_sweep_report(sweep_dir):
    assert cli.main(["report", str(sweep_dir), "--quiet"]) == 0
    p = check_page(sweep_dir / "report.html", ["results", "by-key", "heatmaps", "prediction"])
    text = (sweep_dir / "report.html").read_text()
    assert "wind.steady.speed_mps" in text
    assert "Monte Carlo r95" in text and "scenario is not known" not in text  # scenario from the folder name
    assert len(p.images) >= 2  # error against the key, measured vs predicted
    df = pd.read_csv(sweep_dir / "results.csv")
    assert len(df) == 2


def test_two_key_sweep_report_has_heat_maps(tmp_path):
    rows = []
    for i, (w, a) in enumerate([(w, a) for w in (0.0, 2.0) for a in (0.0, 1.5)]):
        for seed in (0, 1):
            rows.append(
                {
                    "index": len(rows),
                    "seed": seed,
                    "wind.steady.speed_mps": w,
                    "telemetry.attitude.static_deg.noise_sigma": a,
                    "termination": "duration",
                    "raw_p95_error_m": 10 + w + a + seed,
                    "raw_median_error_m": 5 + w,
                    "kalman_final_error_m": 2 + w + 0.1 * seed,
                    "rls_final_error_m": 3 + a,
                }
            )
    d = tmp_path / "sw"
    d.mkdir()
    pd.DataFrame(rows).to_csv(d / "results.csv", index=False)
    path = report.write_report(d, scenario="thesis_orbit")
    p = check_page(path, ["results", "by-key", "heatmaps", "prediction"])
    # two keys; a heat map per figure (4) and one of measured / predicted; measured vs predicted
    assert len(p.images) == 2 + 4 + 1 + 1
    assert "no heat maps" not in path.read_text()


def test_study_report(tmp_path):
    d = tmp_path / "study"
    d.mkdir()
    payload = {
        "seeds": 2,
        "reject_crosswind_deg": 30.0,
        "raw_p95_m": {"without": 14.0, "with": 12.5},
        "mc_r95_m": 13.1,
        "p95_over_r95": 14.0 / 13.1,
        "mc_nominal": {"gimbal_az_deg": 95.0, "gimbal_el_deg": 31.0, "roll_deg": 18.0, "pitch_deg": 6.0},
        "estimators": {
            "kalman": {"without": [4.1, 1.0], "with": [3.2, 0.8], "thesis": [12.2, 11.6]},
            "rls": {"without": [4.5, 1.2], "with": [3.9, 0.9], "thesis": [11.5, 10.9]},
        },
    }
    (d / "study.json").write_text(json.dumps(payload))
    pd.DataFrame(
        [
            {"seed": s, "reject_crosswind_deg": r, "raw_p95_error_m": 13 + s, "kalman_final_error_m": 4 + s, "rls_final_error_m": 4.5 + s}
            for s in (0, 1)
            for r in (None, 30.0)
        ]
    ).to_csv(d / "runs.csv", index=False)
    assert report.folder_kind(d) == "study"
    path = report.write_report(d)
    check_page(path, ["results", "table51", "by-key", "prediction"])
    text = path.read_text()
    assert "12.20" in text and "4.10 +- 1.00" in text and "13.10" in text
    assert "4 runs, 2 seeds," in text and "interrupted" not in text
    # interrupted after 3 runs of 8 (4 seeds asked): the page says so and counts the seeds flown
    payload.update(seeds=4, interrupted=True, runs_finished=3, runs_in_figures={"without": 2, "with": 1})
    (d / "study.json").write_text(json.dumps(payload))
    pd.read_csv(d / "runs.csv").iloc[:3].to_csv(d / "runs.csv", index=False)
    text = report.write_report(d).read_text()
    assert "3 runs, 2 of 4 seeds," in text
    assert "The study was interrupted after 3 finished runs of 8. The figures are over 2 runs without and 1 with" in text


@pytest.mark.skipif(
    not (shutil.which("chromium") or shutil.which("chromium-browser")),
    reason="Debian's chromium is not installed (not installed by the tests)",
)
def test_chromium_opens_the_run_report(run_dir, tmp_path):
    path = report.write_report(run_dir, out=tmp_path / "r.html", screenshot=False)
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    shot = tmp_path / "shot.png"
    proc = subprocess.run(
        [exe, "--headless", "--no-sandbox", "--disable-gpu", f"--screenshot={shot}", "--window-size=1200,2000", path.as_uri()],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert Image.open(shot).size == (1200, 2000)
