"""``cmpdb reproduce all``: one real run of experiments 1-3 on both robots (two worker
processes, ~20 s alone on the 2-core host), and the report's table read back against the
figures in its own report.json: every measured cell comes from the run, none is written in."""

from __future__ import annotations

import html
import json
import re
from pathlib import Path
from typing import Any

import pytest

from server.reports.model import AllReport, ExperimentRun, RobotRun
from server.reports.render import DOCS_WIDTH, markdown_table, results_markdown
from server.reports.versus import PAPER_RATIO, compare
from tests.cli.conftest import invoke
from tests.utils import iiwa_or_skip

ROBOTS = ("coman_arm", "iiwa14")


def _table(markdown: str) -> dict[str, list[str]]:
    """Row label -> [paper, robot 1, robot 2] of report.md's table."""
    rows = {}
    for line in markdown.splitlines():
        if line.startswith("| Exp.") or line.startswith("| Unforeseen"):
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
            rows[cells[0]] = cells[1:]
    return rows


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any], str]:
    iiwa_or_skip()  # the iiwa14 model: skipped without MENAGERIE_ROOT outside CI
    out = tmp_path_factory.mktemp("report")
    results = out / "docs" / "results.md"
    result = invoke("reproduce", "all", "--out", str(out), "--results", str(results))
    assert result.exit_code == 0, result.output
    assert "wrote" in result.output and "all: " in result.output
    return out, json.loads((out / "report.json").read_text()), (out / "report.md").read_text()


def _data(report: dict[str, Any], robot: str, experiment: str) -> dict[str, Any]:
    (run,) = [r for r in report["runs"] if r["robot"] == robot]
    (found,) = [e for e in run["experiments"] if e["name"] == experiment]
    assert found["error"] is None, found["error"]
    return found["data"]


@pytest.mark.slow
def test_every_experiment_ran_on_both_robots(run: tuple[Path, dict[str, Any], str]) -> None:
    out, report, markdown = run
    assert [r["robot"] for r in report["runs"]] == list(ROBOTS)
    for robot in ROBOTS:
        for name in ("reach", "expand", "hammer"):
            assert _data(report, robot, name)
    page = (out / "index.html").read_text()
    images = re.findall(r'<img src="([^"]+)"', page)
    assert len(images) == 2 * 5  # reach, torques, expand, learning_rate, hammer per robot
    assert all((out / image).is_file() for image in images)
    assert "http" not in page.split("<body>")[0]  # self-contained: no fetched style or script
    assert f"Wall time {report['wall_s']:.1f} s" in markdown


@pytest.mark.slow
def test_the_table_holds_the_measured_figures(run: tuple[Path, dict[str, Any], str]) -> None:
    out, report, markdown = run
    table = _table(markdown)
    page = (out / "index.html").read_text()
    for column, robot in enumerate(ROBOTS, start=1):
        reach, expand = _data(report, robot, "reach"), _data(report, robot, "expand")
        iterations = [t["iterations"] for t in reach["targets"]]
        cell = table["Exp. 1: iterations I per target (0, 45, ..., 315 deg)"][column]
        assert cell.startswith(", ".join(map(str, iterations))), cell
        cold, warm = sum(expand["cold"]["iterations"]), sum(expand["warm"]["iterations"])
        ratio_cell = table["Exp. 2: ratio cold / warm iterations"][column]
        assert ratio_cell == f"{cold} vs {warm}, ratio {cold / warm:.2f}", ratio_cell
        assert html.escape(ratio_cell) in page
        final = [t["final_mean_error_m"] * 1e3 for t in reach["targets"]]
        cell = table["Exp. 1: mean tracking error after learning"][column]
        assert cell == f"{min(final):.2f}-{max(final):.2f} mm", cell
        hammer = _data(report, robot, "hammer")["hammer"]
        peak = f"peak {hammer['peak_force_cmp_n']:.0f} / {hammer['peak_force_stiff_n']:.0f} N"
        assert table["Exp. 3: impact force CMP / stiff at equal pre-contact error"][
            column
        ].startswith(peak)
        assert f"cold / warm iterations {cold / warm:.2f}" in markdown  # the deviation
    assert table["Exp. 2: ratio cold / warm iterations"][0].startswith(f"about {PAPER_RATIO:.0f}")
    for robot in ROBOTS:  # the same 8 movements learned twice, in two engines: deterministic
        assert f"{robot}: Exp. 2's cold learning (iterations and final errors) is identical" in (
            markdown
        )


@pytest.mark.slow
def test_results_holds_the_reports_table(run: tuple[Path, dict[str, Any], str]) -> None:
    out, _, markdown = run
    page = (out / "docs" / "results.md").read_text()
    command = f"cmpdb reproduce all --out {out} --results {out / 'docs' / 'results.md'}"
    header = re.escape(f"Written by `{command}` at commit ") + r"([0-9a-f]{7,}|unknown)"
    assert re.search(header, " ".join(page.splitlines())), page[:400]
    assert _table(page) == _table(markdown) and len(_table(page)) >= 10
    assert "](" not in page.replace("](experiments.md)", "")  # no links to the run's figures


def _one_robot_report() -> AllReport:
    failed = ExperimentRun("coman_arm", "hammer", 1.0, {}, (), error="RuntimeError: boom")
    facts = {"dof": 4.0, "friction_min_nm": 0.5, "friction_max_nm": 0.8, "low_kp_n_per_m": 500.0}
    return AllReport((RobotRun("coman_arm", facts, (failed,)),), 1.0, 1, "exact")


def test_results_page_names_its_command_and_commit() -> None:
    report = _one_robot_report()
    comparison = compare(report)
    page = results_markdown(
        report, comparison, command="cmpdb reproduce all --out o", commit="abc1234", out_dir="o"
    )
    lines = page.splitlines()
    assert lines[0].startswith("# Results")
    assert "Written by `cmpdb reproduce all --out o` at commit abc1234 on " in " ".join(lines)
    assert "| | paper (CoMan, real robot) | coman_arm |" in page.replace("|  |", "| |")
    assert markdown_table(comparison) in page
    prose = [line for line in lines if not line.startswith("|")]
    assert max(map(len, prose)) <= DOCS_WIDTH, max(prose, key=len)


def test_a_failed_experiment_is_shown_not_hidden() -> None:
    failed = ExperimentRun("coman_arm", "hammer", 1.0, {}, (), error="RuntimeError: boom")
    facts = {"dof": 4.0, "friction_min_nm": 0.5, "friction_max_nm": 0.8, "low_kp_n_per_m": 500.0}
    report = AllReport((RobotRun("coman_arm", facts, (failed,)),), 1.0, 1, "exact")
    comparison = compare(report)
    hammer_rows = [r for r in comparison.rows if r.label.startswith("Exp. 3: hammering")]
    assert hammer_rows[0].measured == ("failed: RuntimeError: boom",)
    reach_rows = [r for r in comparison.rows if r.label.startswith("Exp. 1")]
    assert all(r.measured == ("not run",) for r in reach_rows)
    assert "coman_arm, hammer: not measured, RuntimeError: boom" in comparison.deviations
    assert any("0.50-0.80 N m" in d for d in comparison.deviations)  # friction from the model
