"""Every results table of README.md and docs/*.md, generated from the committed results.

    python experiments/report.py            # rewrite the tables in place
    python experiments/report.py --check    # exit 1, naming the stale tables, if any would change
    python experiments/report.py --list     # the tables and the files they are read from

A table lives in a Markdown file between two marker comments::

    <!-- report:NAME -->
    ...what this script writes (replaced on every run)...
    <!-- /report:NAME -->

and NAME is one of the functions registered below with ``@table``.  Each reads its figures
from ``benchmarks/results/*`` or ``docs/results/*`` (never from cinfer_jax, except the models
table, which reads the registry: the rest needs no JAX) and returns the Markdown of the table and, under
it, the file and the run it came from (the result file's own recorded fields: its note,
machine, command; else the file's name).  No figure in a table is typed by hand: change a
result file, run the script, commit both.  The paper's own figures, quoted beside ours,
are in ``docs/results/paper_reported.json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import sys
from pathlib import Path
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
BENCH = "benchmarks/results"
DOCS = "docs/results"


TABLES: dict[str, Callable[[], str]] = {}
SOURCES: dict[str, tuple[str, ...]] = {}

MARKER = re.compile(r"<!-- report:([A-Za-z0-9_]+) -->")
BLOCK = re.compile(r"(<!-- report:([A-Za-z0-9_]+) -->)(.*?)(<!-- /report:\2 -->)", re.S)


def table(*sources: str):
    """Register a table generator under its function's name, reading ``sources``."""
    def register(fn):
        TABLES[fn.__name__] = fn
        SOURCES[fn.__name__] = sources
        return fn
    return register


# ---------------------------------------------------------------- helpers

def load(rel: str):
    path = ROOT / rel
    if path.suffix == ".json":
        return json.loads(path.read_text())
    if path.suffix == ".csv":
        with path.open(newline="") as f:
            return list(csv.DictReader(f))
    return path.read_text()


def md(header: list[str], rows: list[list], align: list[str] | None = None) -> str:
    """A Markdown table; ``align`` per column: ``l`` (default) or ``r``."""
    align = align or ["l"] * len(header)
    rule = ["---:" if a == "r" else "---" for a in align]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(rule) + "|"]
    lines += ["| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |" for row in rows]
    return "\n".join(lines)


def source(*parts: str) -> str:
    """The line under a table: which file(s), which run."""
    return "*Source: " + "; ".join(parts) + ".*"


def quoted(text: str) -> str:
    """A result file's own words, on one line, safe inside an italic line and a table cell."""
    return "“" + " ".join(str(text).split()).replace("*", "\\*").replace("|", "\\|") + "”"


def run_of(rel: str, data: dict, *fields: str) -> str:
    """``file`` plus the run fields the file records about itself (those present)."""
    found = [f"{k} {quoted(data[k]) if k in ('note', 'command', 'population') else data[k]}"
             for k in fields if k in data and data[k] not in (None, "")]
    return f"`{rel}`" + (f" ({', '.join(found)})" if found else "")


def f2(x, digits=2):
    return "–" if x is None else f"{x:.{digits}f}"


def frac(k: int, n: int) -> str:
    return f"{k}/{n}"


# ---------------------------------------------------------------- README: the paper's study

@table("cinfer_jax/models/")
def models() -> str:
    """The registry itself (the one table not read from a result file): each model's
    DOF, the paper's parameter count and its typed geometry, from the model files."""
    sys.path.insert(0, str(ROOT))
    import cinfer_jax.models as registry  # noqa: PLC0415  (the only table that needs JAX)

    rows = []
    for name in registry.list_models():
        model = registry.get_model(name)
        geometry = ", ".join(f"`{key}` ({type(kind).__name__})" for key, kind in model.geometry_types.items())
        rows.append([f"`{name}`", model.dof, model.paper_param_count or "–", geometry, model.description])
    return "\n\n".join([md(["model", "DOF", "paper params", "geometry", "phi"], rows, ["l", "r", "r", "l", "l"]),
                         source("the registry (`cinfer_jax.models.list_models()`): each model file's `register_model` "
                                "and the first line of its `phi` docstring")])


@table(f"{DOCS}/model_selection.json", f"{DOCS}/situated.json", f"{DOCS}/paper_reported.json")
def paper_comparison() -> str:
    ms, sit, paper = (load(s) for s in SOURCES["paper_comparison"])
    test = [i for i, s in enumerate(ms["split"]) if s == "test"]
    train = sum(1 for s in ms["split"] if s == "train")

    def ours(sel):
        right = sum(ms["choices"][sel][i] == ms["labels"][i] for i in test)
        return f"{right / len(test):.2f} ({right} of {len(test)})"

    p2, pp, p3 = paper["experiment2_accuracy"], paper["experiment2_penalty"], paper["experiment3"]
    rows = [
        ["Exp. 2 selection accuracy, kinematic tallies", f2(p2["kinematic"]), ours("kinematic")],
        [f"Exp. 2 penalised kinematic (β, γ fitted on {train} training segments)",
         f"{f2(p2['penalized'])} (β {f2(pp['beta'])}, γ {f2(pp['gamma'])})",
         f"{ours('penalized')}, β {f2(ms['beta'])}, γ {f2(ms['gamma'])}"],
        ["Exp. 2 combined kinematic + wrench tallies", f2(p2["combined"]), ours("combined")],
        [f"Exp. 3 constraints identified ({len(sit['demonstrations'])} demonstrations)",
         f"{p3['correct']} of {p3['constraints']}", f"{sit['correct']} of {sit['constraints']}"],
        ["Exp. 3 extraneous segments rejected by the null hypothesis", str(p3["extraneous_rejected"]),
         f"{sit['extraneous_rejected']} ({sit['false_positives']} false positives)"],
    ]
    return "\n\n".join([
        md(["", "paper (its user study)", "cinfer_jax (synthetic study)"], rows),
        source(f"`{DOCS}/model_selection.json` and `{DOCS}/situated.json` (experiments 2 and 3, "
               "`experiments/model_selection.py`, `experiments/situated.py`; the files record no date)",
               f"the paper's column from `{DOCS}/paper_reported.json` ({quoted(paper['source'])})")])


@table(f"{DOCS}/fit_vs_samples_summary.csv")
def fit_vs_samples() -> str:
    rows = load(SOURCES["fit_vs_samples"][0])
    err: dict[tuple[str, str], dict[int, float]] = {}
    windows = set()
    for r in rows:
        err.setdefault((r["model"], r["method"]), {})[int(r["n_samples"])] = float(r["mean_error_m"])
        windows.add(int(r["windows"]))
    goal, at = 0.002, 40

    def n_to(model, method):
        e = err[(model, method)]
        ns = sorted(e)
        for i, n in enumerate(ns):
            if all(e[m] < goal for m in ns[i:]):
                return str(n)
        return f"> {ns[-1]}"

    out = []
    for m in dict.fromkeys(r["model"] for r in rows):  # the file's order: no model list here
        if (m, "kinematic") not in err:
            continue
        out.append([f"`{m}`", n_to(m, "kinematic"), n_to(m, "wrench"),
                    f"{1e3 * err[(m, 'kinematic')][at]:.1f}", f"{1e3 * err[(m, 'wrench')][at]:.1f}"])
    w = "/".join(str(x) for x in sorted(windows))
    return "\n\n".join([
        md(["model", f"kinematic: N to {1e3 * goal:.0f} mm", f"wrench: N to {1e3 * goal:.0f} mm",
            f"kinematic at N={at} (mm)", f"wrench at N={at} (mm)"], out, ["l", "r", "r", "r", "r"]),
        source(f"`{DOCS}/fit_vs_samples_summary.csv` (experiment 1, `experiments/fit_vs_samples.py "
               f"experiment=paper_fit_vs_samples`; {w} windows per cell; the file records no date). "
               f"N to {1e3 * goal:.0f} mm: the fewest samples from which the mean error stays under "
               f"{1e3 * goal:.0f} mm at every larger N of the grid")])


@table(f"{DOCS}/run_times.txt")
def paper_run_times() -> str:
    rel = SOURCES["paper_run_times"][0]
    names = {"exp1": "Exp. 1, fit error vs samples", "exp2": "Exp. 2, model selection", "exp3": "Exp. 3, situated"}
    rows = []
    for line in load(rel).splitlines():
        m = re.match(r"(\w+) rc (\d+) (\d+) s\s*(.*)", line.strip())
        if m:
            rows.append([names.get(m[1], m[1]), m[2], m[3], m[4].strip("() ") or "–"])
    return "\n\n".join([md(["experiment", "exit status", "seconds", "note"], rows, ["l", "r", "r", "l"]),
                        source(f"`{rel}` (wall-clock on the project's 2-core CPU, cold compilation cache)")])


# ---------------------------------------------------------------- the outside validation set

VALIDATION = f"{BENCH}/validation.json"
SELECT_SETS = {"select_3s": "`select_3s/`, 3.33 s demonstrations",
               "noise10x_10s": "`noise10x_10s/`, 10× noise, 10 s",
               "pauses_10s": "`pauses_10s/`, pauses in contact",
               "extra_among_all": "ball_joint, screw, cylindrical among all candidates"}
SELECTORS = ("bic", "bic_kinematic", "combined", "kinematic", "penalized")


def _validation_source(*extra: str) -> str:
    return source(run_of(VALIDATION, load(VALIDATION), "note") + ", written by `benchmarks/validation.py`", *extra)


@table(VALIDATION)
def validation_summary() -> str:
    v = load(VALIDATION)
    s, fits, win, comp, long_, cov = v["select"], v["fits"], v["windows"], v["composites"], v["long"], v["coverage"]
    rows = []
    for key, label in SELECT_SETS.items():
        a = s[key]["accuracy"]
        rows.append([f"select: {label} ({len(s[key]['rows'])} recordings)",
                     f"`bic` (default) {a['bic']:.3f}, `combined` {a['combined']:.3f}"])
    passed = sum(r["pass"] for r in fits["rows"])
    worst = max(fits["rows"], key=lambda r: r["wrench"]["mm"])
    rows.append([f"fit: `fit_10s/`, {len(fits['rows'])} recordings, every model, wrench method, within 1° and 2 mm",
                 f"{frac(passed, len(fits['rows']))} "
                 f"(largest error: `{worst['model']}` {worst['wrench']['mm']:.2f} mm)"])
    rows.append(["12-sample windows, median normal error, wrench / kinematic",
                 ", ".join(f"`{m}` {win[m]['wrench']['median_normal_deg']:.2f}° / "
                           f"{win[m]['kinematic']['median_normal_deg']:.1f}°" for m in win)])
    for name, part, label in (("composites", comp, "`composites/`, espresso-like tasks"),
                              ("long", long_, "`long_recording/`, 5 minutes")):
        c, f = part["changepoint"], part["force"]
        rows.append([f"infer: {label}, true constraints found (changepoint / force segmentation)",
                     f"{frac(c['found'], c['total'])} with {c['extraneous']} extraneous / "
                     f"{frac(f['found'], f['total'])} with {f['extraneous']} extraneous"])
    if "whole" in v:
        w = v["whole"]
        rows.append(["infer: recordings in contact throughout (`select_3s/`, `fit_10s/`, `noise10x_10s/`, "
                     "`pauses_10s/`), found whole with the right model, white / smooth contact forces",
                     f"{frac(w['white']['found'], w['white']['total'])} with {w['white']['extraneous']} extraneous / "
                     f"{frac(w['smooth']['found'], w['smooth']['total'])} with {w['smooth']['extraneous']} extraneous"])
    n = v["noise"]
    within = round(n["white_within_30pct"] * n["white_identified"])
    rows.append(["noise estimate, white contact forces: identified figures within 30 % of the generator's",
                 f"{frac(within, n['white_identified'])} (worst ratio {n['white_worst_ratio']:.2f})"])
    pw = cov["per_window"]
    rows.append(["nominal 95 % regions covering the truth, windows of " + " / ".join(pw) + " samples",
                 " / ".join(f"{pw[k]:.2f}" for k in pw) + " (asked: 0.85–0.99)"])
    return "\n\n".join([md(["outside validation set", "result"], rows), _validation_source()])


@table(VALIDATION)
def validation_select() -> str:
    s = load(VALIDATION)["select"]
    rows = []
    for key, label in SELECT_SETS.items():
        a = s[key]["accuracy"]
        rows.append([label, str(len(s[key]["rows"]))] + [f"{a[k]:.3f}" for k in SELECTORS])
    miss_rows = []
    for key, label in SELECT_SETS.items():
        for r in s[key]["rows"]:
            wrong = [f"`{k}`: {r['choices'][k]}" for k in ("bic", "combined") if r["choices"][k] != r["truth"]]
            if wrong:
                miss_rows.append([f"`{r['file']}`", r["truth"], ", ".join(wrong)])
    out = [md(["set", "recordings"] + [f"`{k}`" for k in SELECTORS], rows, ["l"] + ["r"] * 6)]
    if miss_rows:
        out.append(md(["recording", "truth", "chosen instead"], miss_rows))
    out.append(_validation_source())
    return "\n\n".join(out)


@table(VALIDATION)
def validation_fits() -> str:
    rows = []
    for r in load(VALIDATION)["fits"]["rows"]:
        w, k = r["wrench"], r["kinematic"]
        rows.append([f"`{r['file']}`", r["contact_force"], f"{w['deg']:.3f}", f"{w['mm']:.3f}",
                     f"{k['deg']:.3f}", f"{k['mm']:.3f}", "yes" if r["pass"] else "**no**"])
    return "\n\n".join([
        md(["recording", "contact force", "wrench: deg", "wrench: mm", "kinematic: deg", "kinematic: mm",
            "wrench within 1° and 2 mm"], rows, ["l", "l", "r", "r", "r", "r", "l"]),
        _validation_source("errors: the worst direction (deg) and point or length (mm) of each fit against the "
                           "generator's truth")])


@table(VALIDATION)
def validation_windows() -> str:
    w = load(VALIDATION)["windows"]
    rows = []
    for model, methods in w.items():
        for method, d in methods.items():
            e = np.asarray(d["errors"])
            rows.append([f"`{model}`", method, str(e.size), f"{d['median_normal_deg']:.2f}",
                         f"{np.percentile(e, 90):.2f}", f"{e.max():.2f}"])
    return "\n\n".join([md(["model", "method", "windows", "median normal error (deg)", "90th percentile",
                            "largest"], rows, ["l", "l", "r", "r", "r", "r"]), _validation_source()])


@table(VALIDATION)
def validation_noise() -> str:
    rows_in = load(VALIDATION)["noise"]["rows"]
    out = []
    for force in ("white", "smooth"):
        group = [r for r in rows_in if r["contact_force"] == force]
        for axis in ("position", "orientation", "force", "moment"):
            x = np.asarray([r[axis] for r in group if r[axis] > 0.0])
            out.append([force, axis, f"{x.size} of {len(group)}",
                        f"{np.median(x):.2f}" if x.size else "–", f"{x.min():.2f}" if x.size else "–",
                        f"{x.max():.2f}" if x.size else "–"])
    return "\n\n".join([
        md(["contact force", "figure", "estimated", "median ratio", "lowest", "highest"], out,
           ["l", "l", "r", "r", "r", "r"]),
        _validation_source("ratio: the estimate over the generator's figure; a figure no fit identifies "
                           "(the model's reaction and friction explain the whole wrench) is not estimated "
                           "and not counted")])


@table(VALIDATION)
def validation_segmentation() -> str:
    v = load(VALIDATION)
    rows = []
    for part, label in (("composites", "`composites/`: espresso-like tasks"),
                        ("long", "`long_recording/`: 5 minutes, loaded carries between constraints")):
        c, f = v[part]["changepoint"], v[part]["force"]
        plural = "s" if len(c["rows"]) > 1 else ""
        rows.append([f"{label} ({len(c['rows'])} recording{plural}, {c['total']} constraints)",
                     f"{frac(c['found'], c['total'])}, {c['extraneous']} extraneous, {c['seconds']:.0f} s",
                     f"{frac(f['found'], f['total'])}, {f['extraneous']} extraneous, {f['seconds']:.0f} s"])
    return "\n\n".join([md(["outside recordings (found: a kept segment of the true model, IoU ≥ 0.8)",
                            "`changepoint`", "`force`"], rows), _validation_source()])


@table(VALIDATION)
def validation_coverage() -> str:
    cov = load(VALIDATION)["coverage"]
    windows = list(cov["per_window"])
    rows = []
    for item, cells in cov["per_item"].items():
        rows.append([f"`{item}`"] + [(f"{cells[w]['coverage']:.2f} ({cells[w]['n']}) {cells[w]['interval'][0]:.2f}–"
                                      f"{cells[w]['interval'][1]:.2f}" + ("" if cells[w]["consistent"] else " ✗"))
                                     if w in cells else "–" for w in windows])
    rows.append(["**all items**"] + [f"**{cov['per_window'][w]:.2f}**" for w in windows])
    ident = cov["identified"]
    rows.append(["**identified items**"] + [f"**{ident['per_window'][w]:.2f}**" for w in windows])
    return "\n\n".join([
        md(["item"] + [f"{w} samples" if w != "whole" else "whole recording" for w in windows], rows,
           ["l"] + ["r"] * len(windows)),
        _validation_source(f"cell: the share of nominal 95 % regions that cover the truth (items) and its Wilson "
                           f"95 % interval (✗: the interval misses 0.85–0.99); overall {cov['overall']:.3f}, "
                           f"share of cells within 0.85–0.99: {cov['cells_within_85_99']:.2f}"
                           + (f" (a method covering exactly 95 % would read {cov['cells_within_expected']:.2f} "
                              f"on cells of these sizes, and all of them within with probability "
                              f"{cov['all_within_probability']:.2g})" if "cells_within_expected" in cov else "")
                           + f", consistent with "
                           f"it: {cov['cells_consistent']:.2f}; {cov['unidentified_items']} items flagged "
                           f"unidentified, counted above; the identified items alone: overall "
                           f"{ident['overall']:.3f}")])


ROBUSTNESS = f"{BENCH}/robustness.json"


@table(ROBUSTNESS)
def robustness() -> str:
    r = load(ROBUSTNESS)
    rows = [[e["description"], f"{e['accuracy']:.3f}",
             ", ".join(f"`{t}` as `{c}`" for t, c in e["wrong"]) or "–",
             f"{e['deg_median']:.2f} / {e['deg_worst']:.2f}", f"{e['mm_median']:.2f} / {e['mm_worst']:.2f}"]
            for e in r["effects"].values()]
    return "\n\n".join([md(["effect on `select_3s/` (24 recordings)", "`bic` accuracy", "wrong choices",
                             "true model deg, median / worst", "mm, median / worst"], rows, ["l", "r", "l", "r", "r"]),
                         source(run_of(ROBUSTNESS, r, "date", "note") + ", written by `benchmarks/robustness.py`")])


WINDOW_CALIBRATION = f"{DOCS}/window_calibration.json"


@table(WINDOW_CALIBRATION)
def window_calibration() -> str:
    """Both sources side by side: per item and window length, share (n) and Wilson interval."""
    c = load(WINDOW_CALIBRATION)
    sources = list(c["tables"])
    windows = sorted({w for t in c["tables"].values() for by in t["per_item"].values() for w in by},
                     key=lambda w: (w == "whole", int(w) if w != "whole" else 0))
    items = list(dict.fromkeys(i for t in c["tables"].values() for i in t["per_item"]))
    rows = []
    for item in items:
        for s in sources:
            cells = c["tables"][s]["per_item"].get(item)
            if cells is None:
                continue
            rows.append([f"`{item}`", s] + [
                (f"{cells[w]['coverage']:.2f} ({cells[w]['n']}) {cells[w]['interval'][0]:.2f}–"
                 f"{cells[w]['interval'][1]:.2f}" + ("" if cells[w]["consistent"] else " ✗")) if w in cells else "–"
                for w in windows])
    for s in sources:
        t = c["tables"][s]
        rows.append([f"**all items**", f"**{s}**"] + [f"**{t['per_window'][w]:.2f}**" if w in t["per_window"] else "–"
                                                     for w in windows])
    summary = "; ".join(f"{s}: overall {c['tables'][s]['overall']:.3f}, cells within 0.85–0.99 "
                        f"{c['tables'][s]['cells_within']:.2f}, consistent with it {c['tables'][s]['cells_consistent']:.2f}"
                        for s in sources)
    runs = "; ".join(f"{s}: " + ", ".join(f"{k} {quoted(v)}" for k, v in c["runs"][s].items() if v)
                     for s in sources if s in c.get("runs", {}))
    return "\n\n".join([
        md(["item", "source"] + [f"{w} samples" if w != "whole" else "whole recording" for w in windows], rows,
           ["l", "l"] + ["r"] * len(windows)),
        source(f"`{WINDOW_CALIBRATION}`", runs, "cell: share of nominal 95 % regions holding the truth (items) "
               "and its Wilson 95 % interval; ✗: the interval misses 0.85–0.99", summary)])


# ---------------------------------------------------------------- uncertainty: synthetic calibration

CALIBRATION = f"{DOCS}/uncertainty_calibration.json"


@table(CALIBRATION)
def calibration() -> str:
    c = load(CALIBRATION)
    rows = []
    for m in c["per_model"]:
        items = ", ".join(f"{k.split('.', 1)[1]} {v:.2f}" for k, v in c["per_item"].items() if k.startswith(m + "."))
        rows.append([f"`{m}`", f"{c['per_model'][m]:.3f}", f"{c['per_model_classical'][m]:.3f}", items,
                     f"{c['timings_s'][m]:.0f}"])
    rows.append(["**all**", f"**{c['coverage']:.3f}**", f"**{c['coverage_classical']:.3f}**",
                 f"{c['items']} items, {c['flagged_items']} flagged", f"{c['total_s']:.0f}"])
    return "\n\n".join([
        md(["model", "sandwich (default)", "classical s²(JᵀWJ)⁻¹", "per item (sandwich)", "seconds"], rows,
           ["l", "r", "r", "l", "r"]),
        source(run_of(CALIBRATION, c, "command", "machine") + f"; {c['fits']} fits; share of nominal 95 % "
               "regions that cover the synthetic truth")])


# ---------------------------------------------------------------- selectors side by side

SELECTOR_RUNS = (f"{BENCH}/selector_study.json", f"{BENCH}/selector_study_seed1.json",
                 f"{BENCH}/selector_study_small.json", f"{BENCH}/selector_study_v1_fit_scales.json")
STUDY_SELECTORS = ("combined", "kinematic", "penalized", "bic", "bic_kinematic")


@table(SELECTOR_RUNS[0])
def selector_study() -> str:
    rel = SELECTOR_RUNS[0]
    s = load(rel)
    rows = []
    for noise, label in (("x1", "paper noise"), ("x10", "10× noise")):
        for kind, klabel in (("with_wrench", ""), ("pose_only", " pose-only")):
            e = s["experiment2"][noise][kind]
            rows.append([f"Exp. 2{klabel}, {label} ({e['test_segments']} test segments)"]
                        + [f"{e['accuracy'][k]:.3f}" for k in STUDY_SELECTORS])
    for noise, label in (("x1", "paper noise"), ("x10", "10× noise")):
        e = s["experiment3"].get(noise)
        if not e:
            continue
        by = e["by_selector"]
        rows.append([f"Exp. 3 constraints identified, {label} ({e['demonstrations']} demonstrations)"]
                    + [frac(by[k]["correct"], by[k]["constraints"]) if k in by else "–" for k in STUDY_SELECTORS])
        po = e["pose_only"]
        rows.append([f"Exp. 3 pose-only spans, {label}"]
                    + [frac(po["correct"][k], po["spans"]) if k in po["correct"] else "–" for k in STUDY_SELECTORS])
    e1 = s["experiment2"]["x1"]["with_wrench"]
    ties = e1["test_segments_with_ties"]
    rows.append(["Exp. 2 test segments with tied scores, paper noise"]
                + [str(ties[k]) if k in ties else "–" for k in STUDY_SELECTORS])
    grid = ", ".join(f"{lab}: β {s['experiment2'][n]['with_wrench']['beta']:.1f}, "
                     f"γ {s['experiment2'][n]['with_wrench']['gamma']:.2f}"
                     for n, lab in (("x1", "paper noise"), ("x10", "10×")))
    return "\n\n".join([
        md(["test accuracy"] + [f"`{k}`" for k in STUDY_SELECTORS], rows, ["l"] + ["r"] * 5),
        source(f"`{rel}` (Exp. 2: {quoted(s['population']['experiment2'])}; Exp. 3: "
               f"{quoted(s['population']['experiment3'])}), written by `benchmarks/selector_study.py` in "
               f"{s['seconds']:.0f} s", f"the penalised selector's grid search gave {grid}")])


@table(*SELECTOR_RUNS)
def selector_study_runs() -> str:
    rows = []
    for rel in SELECTOR_RUNS:
        s = load(rel)
        e2 = s["experiment2"]
        ww = [e2[n]["with_wrench"]["accuracy"] for n in ("x1", "x10")]
        po = [e2[n]["pose_only"]["accuracy"] for n in ("x1", "x10")]
        rows.append([f"`{Path(rel).name}`", str(e2["x1"]["with_wrench"]["test_segments"]),
                     " / ".join(f"{a['bic']:.3f}" for a in ww), " / ".join(f"{a['combined']:.3f}" for a in ww),
                     " / ".join(f"{a['bic_kinematic']:.3f}" for a in po),
                     " / ".join(f"{a['penalized']:.3f}" for a in po)])
    pops = "; ".join(f"`{Path(r).name}`: {quoted(load(r)['population']['experiment2'])}" for r in SELECTOR_RUNS)
    return "\n\n".join([
        md(["run", "test segments", "`bic` 1× / 10×", "`combined` 1× / 10×", "pose-only `bic_kinematic` 1× / 10×",
            "pose-only `penalized` 1× / 10×"], rows, ["l", "r", "r", "r", "r", "r"]),
        source(f"`{BENCH}/selector_study*.json` (Exp. 2 of `benchmarks/selector_study.py`); populations: " + pops)])


# ---------------------------------------------------------------- changepoints

CHANGEPOINT = f"{BENCH}/changepoint.json"


def _changepoint_source() -> str:
    c = load(CHANGEPOINT)
    return source(run_of(CHANGEPOINT, c, "note") + f", written by `benchmarks/changepoint_study.py"
                  f"{' --quick' if c.get('quick') else ''}`, seeds {', '.join(str(s) for s in c['seeds'])}")


@table(CHANGEPOINT)
def changepoint_contiguous() -> str:
    c = load(CHANGEPOINT)
    cp, fo = c["contiguous_changepoint"], c["contiguous_force"]

    def err(d):
        if d["median_boundary_error_s"] is None:
            return f"– (all {d['boundaries']} missed)"
        return f"{d['median_boundary_error_s']:.3f} s / {d['max_boundary_error_s']:.3f} s"

    def seconds(d):
        return f"{sum(r['seconds'] for r in d['recordings']):.0f} s"

    rows = [["median / largest boundary error", err(cp), err(fo)],
            [f"boundaries missed (of {cp['boundaries']})", str(cp["missed"]), str(fo["missed"])],
            ["spurious changepoints (over 0.5 s from a true one)", str(cp["spurious"]), str(fo["spurious"])],
            ["pieces with the right model (carries: rejected)",
             frac(round(cp["accuracy"] * cp["pieces"]), cp["pieces"]),
             frac(round(fo["accuracy"] * fo["pieces"]), fo["pieces"])],
            ["time of the study (incl. compiling)", seconds(cp), seconds(fo)]]
    tasks = sorted({r["task"] for r in cp["recordings"]})
    return "\n\n".join([
        md([f"contiguous composites ({len(cp['recordings'])} recordings: {', '.join(tasks)})", "`changepoint`",
            "`force`"], rows),
        _changepoint_source()])


@table(CHANGEPOINT)
def changepoint_espresso() -> str:
    c = load(CHANGEPOINT)
    cp, fo = c["espresso_changepoint"], c["espresso_force"]
    rows = [["constraints found with the right model", frac(cp["correct"], cp["constraints"]),
             frac(fo["correct"], fo["constraints"])],
            ["extraneous segments kept (false positives)", str(cp["false_positives"]), str(fo["false_positives"])],
            ["extraneous segments rejected", str(cp["extraneous_rejected"]), str(fo["extraneous_rejected"])],
            ["study time (incl. compiling)", f"{cp['seconds']:.0f} s", f"{fo['seconds']:.0f} s"]]
    return "\n\n".join([
        md([f"espresso study (candidates {', '.join(cp['classes'])}; selector `{cp['selector']}`)",
            "`changepoint`", "`force`"], rows),
        _changepoint_source()])


@table(CHANGEPOINT)
def changepoint_long() -> str:
    lr = load(CHANGEPOINT)["long_recording"]
    found = [b["time"] for b in lr["found_boundaries"]]
    rows = []
    for t in lr["true_boundaries_s"]:
        near = min(found, key=lambda x: abs(x - t))
        rows.append([f"true boundary at {t:.2f} s", f"found at {near:.3f} s (error {abs(near - t):.3f} s)"])
    segs = "; ".join(f"{a:.1f}–{b:.1f} s {m}" for a, b, m in lr["segments"])
    rows.append(["segments kept", segs])
    rows.append(["spans rejected", "; ".join(f"{a:.1f}–{b:.1f} s" for a, b in lr["rejected"])])
    rows.append(["`infer(segmentation=\"changepoint\")` cold / warm",
                 f"{lr['changepoint_cold_s']:.0f} s / {lr['changepoint_warm_s']:.0f} s"])
    rows.append(["`infer(segmentation=\"force\")` warm", f"{lr['force_warm_s']:.0f} s"])
    return "\n\n".join([
        md([f"{lr['duration_s']:.0f} s contiguous recording ({lr['samples']} samples, one force run)", ""], rows),
        _changepoint_source()])


# ---------------------------------------------------------------- performance

LATENCY, LATENCY_QUICK = f"{BENCH}/latency.json", f"{BENCH}/latency_quick.json"
SPEED, SPEED_QUICK = f"{BENCH}/fitting_speed.json", f"{BENCH}/fitting_speed_quick.json"


def _machine(d: dict) -> str:
    parts = [f"{k} {d[k]}" for k in ("date", "machine", "cpus", "devices", "jax") if k in d]
    return ", ".join(parts)


def _cli_table(rel: str) -> str:
    d = load(rel)
    rows = []
    for name, c in d["cli"].items():
        runs = c.get("warm_runs_s")
        cache = c.get("cache")
        rows.append([f"`{c['command']}`", f"{c['cold_s']:.1f}", f"{c['warm_s']:.1f}"]
                    + ([", ".join(f"{x:.2f}" for x in runs)] if runs is not None else [])
                    + ([f"{cache['executables']}", f"{cache['executable_bytes'] / 1e6:.1f}",
                        f"{cache['serial_load_s']:.2f}"] if cache else []))
    header = ["command (fresh process)", "cold s (empty caches)", "warm s"]
    if any("warm_runs_s" in c for c in d["cli"].values()):
        header = header[:2] + ["warm s (median)", "warm runs s"]
    if any("cache" in c for c in d["cli"].values()):
        header += ["executables cached", "MB", "s to load them one by one"]
    extra = ""
    s = d.get("summary", {})
    if "api_fit_vs_cli" in s:
        extra = (f"; a script's warm `cj.fit` takes {s['api_fit_vs_cli']:.2f}× and `cj.select` "
                 f"{s['api_select_vs_cli']:.2f}× the warm CLI's time")
    return "\n\n".join([md(header, rows, ["l"] + ["r"] * (len(header) - 1)),
                        source(f"`{rel}` ({_machine(d)}), written by `benchmarks/latency.py"
                               f"{' --quick' if 'quick' in rel else ''}`" + extra)])


@table(LATENCY)
def latency_cli() -> str:
    return _cli_table(LATENCY)


@table(LATENCY_QUICK)
def latency_cli_quick() -> str:
    return _cli_table(LATENCY_QUICK)


@table(LATENCY)
def latency_programs() -> str:
    d = load(LATENCY)
    rows = []
    for r in d["in_process"]:
        f, m, lm = r["fit"], r["metrics"], r["lm_step"]
        rows.append([f"`{r['model']}`", f"{f['trace_s']:.2f}", f"{f['lower_s']:.2f}", f"{f['compile_s']:.2f}",
                     f"{f['run_s']:.2f}", f"{m['compile_s']:.2f}", f"{1e3 * m['run_s']:.0f}",
                     f"{lm['flops_per_sample']:,.0f}", f"{lm['gflops_per_s']:.1f}", f"{lm['us_per_sample']:.2f}"])
    return "\n\n".join([
        md(["model", "fit: trace s", "lower s", "XLA compile s", "warm run s", "metrics: compile s", "run ms",
            "LM step: flop per lane-sample", "GFLOP/s", "µs per sample"], rows, ["l"] + ["r"] * 9),
        source(f"`{LATENCY}` ({_machine(d)}), written by `benchmarks/latency.py`: per model, in process, "
               "a 10 s recording at 120 Hz, default `FitConfig`, empty caches; flop counts from XLA's cost analysis")])


@table(LATENCY_QUICK)
def latency_programs_quick() -> str:
    d = load(LATENCY_QUICK)
    rows = []
    for r in d["in_process"]:
        for prog in ("starts", "fit", "summary", "metrics"):
            if prog in r:
                p = r[prog]
                size = [f"{p[k]:,}" if k in p else "–" for k in ("hlo_instructions", "fusions")]
                rows.append([f"`{r['model']}`", prog, f"{p['trace_s']:.2f}", f"{p['lower_s']:.2f}",
                             f"{p['compile_s']:.2f}", f"{p['first_run_s']:.3f}", f"{p['run_s']:.3f}", *size,
                             f"{p['executable_mb']:.2f}" if p.get("executable_mb") is not None else "–"])
    return "\n\n".join([
        md(["model", "program", "trace s", "lower s", "XLA compile s", "first run s", "warm run s",
            "HLO instructions", "fusions", "executable MB"], rows, ["l", "l"] + ["r"] * 8),
        source(f"`{LATENCY_QUICK}` ({_machine(d)}), written by `benchmarks/latency.py --quick`")])


def _speed_table(rel: str) -> str:
    """The table `benchmarks/summarize.py` prints, with its source."""
    report = load(rel)
    rows = []
    for c in report["cases"]:
        t, r = c["per_fit_s"], c["ratios"]
        same = "yes" if c["same_accuracy"] else ("ours closer" if c["d_no_worse_than_scipy"] else "no")
        rows.append([f"`{c['model']}`", c["n_samples"], f"{1e3 * t['a_scipy_fd']:.0f}",
                     f"{1e3 * t['b_scipy_jaxgrad']:.0f}", f"{1e3 * t['c_loop']:.2f}", f"{1e3 * t['d_batched']:.2f}",
                     f"{r['a/d']:.0f}", f"{r['b/d']:.0f}", f"{r['c/d']:.2f}", same])
    s = report["summary"]
    rows.append(["**workload**", "", "", "", "", "", f"**{s['speedup_vs_scipy_fd']:.0f}**",
                 f"**{s['speedup_vs_scipy_jaxgrad']:.0f}**", f"**{s['batched_vs_loop']:.2f}**",
                 f"{s['same_accuracy_cells']}/{s['cells']}"])
    return "\n\n".join([
        md(["model", "N", "(a) scipy FD ms", "(b) scipy + JAX grad ms", "(c) loop ms", "(d) batched ms", "a/d", "b/d",
            "c/d", "same fit"], rows, ["l"] + ["r"] * 8 + ["l"]),
        source(f"`{rel}` ({_machine(report)}; {report['windows']} windows × {report['restarts']} restarts × "
               f"{report['irls_iterations']} IRLS iterations; scipy on {report['scipy_subset']}), written by "
               f"`benchmarks/fitting_speed.py{' --quick' if report.get('quick') else ''}`; the batched programs "
               f"compiled in {s['compile_s']:.1f} s in all, peak RSS {s['peak_rss_mb']:.0f} MB")])


@table(SPEED)
def fitting_speed() -> str:
    return _speed_table(SPEED)


@table(SPEED_QUICK)
def fitting_speed_quick() -> str:
    return _speed_table(SPEED_QUICK)


@table(SPEED, SPEED_QUICK)
def fitting_speed_scaling() -> str:
    rows = []
    for rel in (SPEED, SPEED_QUICK):
        for model, t in load(rel)["summary"]["time_vs_n"].items():
            rows.append([f"`{Path(rel).name}`", f"`{model}`", f"{1e3 * t['ms_per_sample']:.1f}",
                         f"{t['intercept_ms']:.2f}", f"{t['r2']:.3f}"])
    return "\n\n".join([md(["run", "model", "batched: µs per sample and fit", "intercept ms", "r²"], rows,
                           ["l", "l", "r", "r", "r"]),
                        source(f"`{SPEED}` and `{SPEED_QUICK}` (`summary.time_vs_n`: a line fitted to the "
                               "batched time per fit against N)")])


@table(f"{BENCH}/solver_batching.json")
def solver_batching() -> str:
    rel = SOURCES["solver_batching"][0]
    d = load(rel)
    rows = []
    for key, label in (("lm", "Levenberg–Marquardt (default)"), ("bfgs", "BFGS (jaxopt, the paper's optimiser)")):
        s = d[key]
        rows.append([label, f"{1e3 * s['batched_per_fit_s']:.2f}", f"{1e3 * s['loop_per_fit_s']:.2f}",
                     f"{s['batched_vs_loop']:.2f}", f"{s['compile_batched_s']:.1f}", f"{s['best_objective']:.6f}",
                     frac(s["converged_restarts"], d["restarts"])])
    return "\n\n".join([
        md(["solver", "batched ms per fit", "loop ms per fit", "loop / batched", "compile s (batched)",
            "best objective", "converged restarts"], rows, ["l"] + ["r"] * 6),
        source(f"`{rel}` ({_machine(d)}; one planar-relaxed wrench fit, {d['samples']} samples, {d['restarts']} "
               f"restarts in one vmapped call, {d['irls_iterations']} IRLS iteration), written by "
               f"`benchmarks/solver_batching.py`; LM is {d['lm_vs_bfgs_batched']:.0f}× faster than BFGS batched")])


# ---------------------------------------------------------------- rewriting the files

def markdown_files() -> list[Path]:
    return [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))


def render(text: str, path: Path, problems: list[str]) -> tuple[str, list[str]]:
    """``text`` with every table block regenerated; the names of the blocks that changed."""
    opened = MARKER.findall(text)
    closed = re.findall(r"<!-- /report:([A-Za-z0-9_]+) -->", text)
    for name in sorted(set(opened) | set(closed)):
        if opened.count(name) != closed.count(name):
            problems.append(f"{path.relative_to(ROOT)}: report:{name} has {opened.count(name)} opening and "
                            f"{closed.count(name)} closing markers")
    changed: list[str] = []

    def replace(m: re.Match) -> str:
        name = m.group(2)
        if name not in TABLES:
            problems.append(f"{path.relative_to(ROOT)}: unknown table report:{name}")
            return m.group(0)
        body = "\n\n" + TABLES[name]().strip() + "\n\n"
        if body != m.group(3):
            changed.append(name)
        return m.group(1) + body + m.group(4)

    return BLOCK.sub(replace, text), changed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if any table is stale (write nothing)")
    ap.add_argument("--list", action="store_true", help="list the tables and their result files")
    args = ap.parse_args(argv)
    if args.list:
        placed = {n: str(p.relative_to(ROOT)) for p in markdown_files() for n in MARKER.findall(p.read_text())}
        for name, srcs in SOURCES.items():
            print(f"{name} [{placed.get(name, 'not placed')}]: {', '.join(srcs)}")
        return 0
    problems: list[str] = []
    stale: list[str] = []
    for path in markdown_files():
        text = path.read_text()
        new, changed = render(text, path, problems)
        stale += [f"{path.relative_to(ROOT)}: {name}" for name in changed]
        if new != text and not args.check:
            path.write_text(new)
    for p in problems:
        print(f"report: {p}", file=sys.stderr)
    if args.check:
        for s in stale:
            print(f"report: stale table {s} (run python experiments/report.py)", file=sys.stderr)
        return 1 if stale or problems else 0
    for s in stale:
        print(f"report: rewrote {s}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
