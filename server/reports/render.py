"""``report.md`` and a self-contained ``index.html`` (inline style, no scripts, no network;
the PNGs lie next to it under ``<robot>/``) from an AllReport and its Comparison."""

from __future__ import annotations

import html
import os
import platform
import textwrap
import time

from server.reports.model import AllReport
from server.reports.versus import Comparison

#: Prose lines of docs/ pages are at most this long.
DOCS_WIDTH = 100
TITLE = "Reproduction report: Petrič et al., Compliant Movement Primitives"
#: Figure file -> what it shows, and the paper's figure it sits beside.
CAPTIONS = {
    "reach.png": "Exp. 1: the 8 reaches, first (blue) and learned (black) paths (like Fig. 2)",
    "torques.png": "Exp. 1: TP evolution for g = [0.1, -0.1] learned from zero (like Fig. 3, left)",
    "expand.png": "Exp. 2: database expansion with GPR, order I..VIII (like Fig. 4)",
    "learning_rate.png": "Exp. 2: mean error per iteration, cold vs warm (like Fig. 5)",
    "hammer.png": "Exp. 3: hammering, z per iteration and the contact force (like Fig. 6)",
}
STYLE = """
body { font-family: sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em; }
table { border-collapse: collapse; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.3em 0.5em; vertical-align: top; text-align: left; }
th { background: #eee; }
figure { display: inline-block; margin: 0.5em; max-width: 560px; }
img { max-width: 100%; }
figcaption { font-size: 0.85em; }
"""


def _meta(report: AllReport) -> list[str]:
    timings = "; ".join(
        f"{run.robot} " + ", ".join(f"{e.name} {e.seconds:.1f} s" for e in run.experiments)
        for run in report.runs
    )
    return [
        f"Wall time {report.wall_s:.1f} s ({report.workers} worker processes, "
        f"{report.engine} engine, {os.cpu_count()} cores {platform.machine()}, load average "
        f"{_load(report)} at the end, {time.strftime('%Y-%m-%d %H:%M')}).",
        f"Per experiment: {timings}.",
        "I = learning iterations (the paper's I); each converged result adds one execution "
        "with the TP fixed, the check of what is stored. Figures: cold = learned from a zero "
        "TP, warm = from the GPR estimate over the targets learned before. Learning time: "
        "the executions' robot motion (executions x movement duration), and the computer's.",
    ]


def _load(report: AllReport) -> str:
    return " / ".join(f"{x:.1f}" for x in report.load_average) or "unknown"


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def markdown_table(comparison: Comparison) -> str:
    head = ["", "paper (CoMan, real robot)", *comparison.robots]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in comparison.rows:
        cells = [row.label, row.paper, *row.measured]
        lines.append("| " + " | ".join(_md_cell(c) for c in cells) + " |")
    return "\n".join(lines)


def markdown_report(report: AllReport, comparison: Comparison) -> str:
    parts = [f"# {TITLE}", "", *_meta(report), "", "## Paper vs this run", ""]
    parts += [markdown_table(comparison), "", "## Deviations from the paper", ""]
    parts += [f"- {d}" for d in comparison.deviations]
    parts += ["", "## Checks", "", *(f"- {c}" for c in comparison.checks), "", "## Figures"]
    for run in report.runs:
        parts += ["", f"### {run.robot}", ""]
        for experiment in run.experiments:
            for path in experiment.files:
                name = path.rsplit("/", 1)[-1]
                if name.endswith(".png"):
                    parts += [f"![{CAPTIONS.get(name, name)}]({path})", ""]
                else:
                    parts += [f"[{path}]({path}): every figure of {experiment.name}", ""]
    return "\n".join(parts) + "\n"


def results_markdown(
    report: AllReport, comparison: Comparison, *, command: str, commit: str, out_dir: str
) -> str:
    """docs/results.md: report.md's table, deviations and checks, headed by what wrote them.

    No figures: they lie under ``out_dir``, which is not committed, and a page of docs/ may
    only link to files that are.
    """
    written = time.strftime("%Y-%m-%d %H:%M %Z")
    header = (
        f"Written by `{command}` at commit {commit} on {written}. Do not edit it: run the "
        f"command again. The figures lie in the run's folder (`{out_dir}/index.html`), with "
        f"every number in `{out_dir}/report.json`; neither is committed. What each experiment "
        "does, and why a result differs from the paper: [experiments.md](experiments.md)."
    )
    parts = ["# Results: the experiments of Petrič et al., in simulation", "", _wrapped(header)]
    for line in _meta(report):
        parts += ["", _wrapped(line)]
    parts += ["", "## Paper vs this run", "", markdown_table(comparison), ""]
    parts += [
        "## Deviations from the paper",
        "",
        *(_wrapped(d, "- ") for d in comparison.deviations),
    ]
    parts += ["", "## Checks", "", *(_wrapped(c, "- ") for c in comparison.checks)]
    return "\n".join(parts) + "\n"


def _wrapped(text: str, bullet: str = "") -> str:
    """``text`` as lines of at most ``DOCS_WIDTH`` characters (a table row is never wrapped)."""
    return textwrap.fill(
        text,
        DOCS_WIDTH,
        initial_indent=bullet,
        subsequent_indent=" " * len(bullet),
        break_long_words=False,
        break_on_hyphens=False,
    )


def html_report(report: AllReport, comparison: Comparison) -> str:
    e = html.escape
    head = ["", "paper (CoMan, real robot)", *comparison.robots]
    table = ["<table>", "<tr>" + "".join(f"<th>{e(h)}</th>" for h in head) + "</tr>"]
    for row in comparison.rows:
        cells = [f"<th>{e(row.label)}</th>", f"<td>{e(row.paper)}</td>"]
        cells += [f"<td>{e(m)}</td>" for m in row.measured]
        table.append("<tr>" + "".join(cells) + "</tr>")
    table.append("</table>")
    body = [f"<h1>{e(TITLE)}</h1>", *(f"<p>{e(line)}</p>" for line in _meta(report))]
    body += ["<h2>Paper vs this run</h2>", *table, "<h2>Deviations from the paper</h2>", "<ul>"]
    body += [f"<li>{e(d)}</li>" for d in comparison.deviations] + ["</ul>", "<h2>Checks</h2>"]
    body += ["<ul>", *(f"<li>{e(c)}</li>" for c in comparison.checks), "</ul>"]
    body.append("<h2>Figures</h2>")
    for run in report.runs:
        body.append(f"<h3>{e(run.robot)}</h3>")
        for experiment in run.experiments:
            for path in experiment.files:
                name = path.rsplit("/", 1)[-1]
                if name.endswith(".png"):
                    caption = e(CAPTIONS.get(name, name))
                    body.append(
                        f'<figure><img src="{e(path)}" alt="{caption}">'
                        f"<figcaption>{caption}</figcaption></figure>"
                    )
                else:
                    body.append(f'<p><a href="{e(path)}">{e(path)}</a></p>')
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{e(TITLE)}</title><style>{STYLE}</style></head><body>\n"
        + "\n".join(body)
        + "\n</body></html>\n"
    )
