"""Summary (yield overall / per limit / per gear pair, worst cases) and the static report.

``summary.json`` is :func:`summarize`; the console text is :func:`format_summary`;
``report.html`` (:func:`write_report`) is one self-contained file (PNG figures embedded as data
URIs, also saved under ``report/``): KPI histograms with the limit lines, yield per gear pair and
limit, each limited KPI against each varied parameter (pass/fail coloured), the failure rate over
each parameter's range (the failure map), the rank-correlation sensitivity table and the worst
cases with their reproduce commands.
"""

from __future__ import annotations

import base64
import html
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .spec import CampaignSpec, Limit

WORST_PER_KPI = 3
PASS_COLOR, FAIL_COLOR, ERROR_COLOR = "#2b8cbe", "#e34a33", "#999999"


def _num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(float(v))


def numeric_params(spec: CampaignSpec, rows: Sequence[dict[str, Any]]) -> list[str]:
    out = []
    for p in spec.varied:
        if p.key in ("template", "controller", "seed"):  # the noise seed is an id, not a quantity
            continue
        if rows and all(_num(r.get(p.key)) for r in rows):
            out.append(p.key)
    return out


def categorical_params(spec: CampaignSpec) -> list[str]:
    """``gear_pair`` and the varied parameters that take a few discrete values."""
    return ["gear_pair"] + [p.key for p in spec.varied
                            if p.key != "template" and (p.key == "controller" or p.dist.kind in ("choice", "grid"))]


# ----------------------------------------------------------------------------------------------
def summarize(spec: CampaignSpec, rows: Sequence[dict[str, Any]], execution: dict[str, Any] | None = None,
              missing: Sequence[int] = ()) -> dict[str, Any]:
    rows = sorted(rows, key=lambda r: r["case_id"])
    n = len(rows)
    passed = sum(1 for r in rows if r["pass"])
    errors = [r for r in rows if r["error"]]
    limits = []
    for lim in spec.limits:
        ok = sum(1 for r in rows if r.get(f"pass.{lim.kpi}"))
        y = ok / n if n else 0.0
        limits.append({"kpi": lim.kpi, "limit": lim.describe(), "passed": ok, "failed": n - ok,
                       "yield": round(y, 6), "target_yield": lim.target_yield, "met": y >= lim.target_yield})
    per_gp: dict[str, Any] = {}
    for gp in sorted({r["gear_pair"] for r in rows}):
        sub = [r for r in rows if r["gear_pair"] == gp]
        per_gp[gp] = {
            "cases": len(sub),
            "yield": round(sum(1 for r in sub if r["pass"]) / len(sub), 6),
            "errors": sum(1 for r in sub if r["error"]),
            "limits": {lim.kpi: round(sum(1 for r in sub if r.get(f"pass.{lim.kpi}")) / len(sub), 6)
                       for lim in spec.limits},
        }
    worst: dict[str, Any] = {}
    for lim in spec.limits:
        cand = [r for r in rows if not r["error"]]
        if lim.equals is not None:  # a pass/fail criterion: only the cases that fail it
            cand = [r for r in cand if not r.get(f"pass.{lim.kpi}")]
        cand.sort(key=lambda r: (-lim.badness(r.get(lim.kpi)), r["case_id"]))
        if not cand or len({repr(r.get(lim.kpi)) for r in cand}) == 1 and all(r.get(f"pass.{lim.kpi}") for r in cand):
            continue  # nothing fails and every case has the same value: no worst case to show
        worst[lim.kpi] = [{"case_id": r["case_id"], "value": r.get(lim.kpi), "pass": bool(r.get(f"pass.{lim.kpi}")),
                           "reproduce": r["reproduce"]} for r in cand[:WORST_PER_KPI]]
    return {
        "campaign": spec.name,
        "description": spec.description,
        "spec": spec.source,
        "fingerprint": spec.fingerprint,
        "seed": spec.seed,
        "cases": spec.cases,
        "completed": n,
        "missing": len(missing),
        "missing_case_ids": list(missing)[:100],
        "errors": len(errors),
        "error_examples": [{"case_id": r["case_id"], "error": r["error"], "reproduce": r["reproduce"]}
                           for r in errors[:5]],
        "yield": round(passed / n, 6) if n else 0.0,
        "passed": passed,
        "limits": limits,
        "per_gear_pair": per_gp,
        "worst": worst,
        "parameters": {p.key: p.dist.describe() for p in spec.params},
        "execution": execution or {},
    }


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def format_summary(s: dict[str, Any]) -> str:
    lines = [f"campaign {s['campaign']}: {s['completed']}/{s['cases']} cases"
             + (f" ({s['missing']} missing: --resume runs them)" if s["missing"] else "")
             + f", {s['errors']} raised; yield {_pct(s['yield'])} ({s['passed']} within every limit)"]
    if s["limits"]:
        w = max(len(lim["limit"]) for lim in s["limits"])
        lines.append("yield per limit:")
        for lim in s["limits"]:
            target = f"target {_pct(lim['target_yield'])} {'met' if lim['met'] else 'NOT met'}"
            lines.append(f"  {lim['limit']:<{w}}  {_pct(lim['yield']):>8}  ({lim['failed']} fail; {target})")
    if s["per_gear_pair"]:
        lines.append("yield per gear pair:")
        for gp, d in s["per_gear_pair"].items():
            worst_lim = min(d["limits"].items(), key=lambda kv: kv[1]) if d["limits"] else None
            extra = f"; lowest: {worst_lim[0]} {_pct(worst_lim[1])}" if worst_lim else ""
            lines.append(f"  {gp}: {_pct(d['yield']):>8} of {d['cases']} cases{extra}")
    if s["worst"]:
        lines.append("worst cases per KPI:")
        for kpi, items in s["worst"].items():
            for it in items[:1 if len(s["worst"]) > 6 else 2]:
                v = it["value"]
                vs = f"{v:.4g}" if _num(v) else str(v)
                lines.append(f"  {kpi} = {vs} (case {it['case_id']}{'' if it['pass'] else ', fails'}): {it['reproduce']}")
    for e in s["error_examples"][:3]:
        lines.append(f"  error in case {e['case_id']}: {e['error']}")
    ex = s.get("execution") or {}
    if ex.get("cases_run"):
        lines.append(f"ran {ex['cases_run']} cases on {ex['workers']} worker(s) ({ex['scheduler']}) in "
                     f"{ex['wall_s']:.1f} s: {ex['cases_per_s']:.2f} cases/s, scheduling overhead "
                     f"{_pct(ex['overhead_fraction'])}, batches of {ex['batch_size']}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------
# figures
# ----------------------------------------------------------------------------------------------
def _fig_png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


def _grid(n: int, ncols: int = 3) -> tuple[int, int]:
    ncols = max(1, min(ncols, n))
    return math.ceil(n / ncols), ncols


def _limit_lines(ax, lim: Limit, vertical: bool) -> None:
    for v in (lim.min, lim.max):
        if v is not None:
            (ax.axvline if vertical else ax.axhline)(v, color="k", ls="--", lw=1.2)


def _edges_on_limit(lo: float, hi: float, lim: Limit, n: int = 30):
    """About ``n`` equal bins over [lo, hi] with a limit value on a bin edge (no bin mixes
    passing and failing cases)."""
    if not hi > lo:
        return 10
    w = (hi - lo) / n
    anchor = lim.min if lim.min is not None else lim.max
    if anchor is None:
        return np.linspace(lo, hi, n + 1)
    k0 = math.floor((lo - anchor) / w)
    k1 = math.ceil((hi - anchor) / w)
    return anchor + w * np.arange(k0, k1 + 1)


def fig_histograms(spec: CampaignSpec, rows) -> bytes | None:
    import matplotlib.pyplot as plt

    def criterion(lim: Limit) -> bool:  # pass/fail flags and counters with (almost) one value
        vals = {r.get(lim.kpi) for r in rows if _num(r.get(lim.kpi))}
        return lim.equals is not None or len(vals) <= 2

    lims = [lim for lim in spec.limits if not criterion(lim)]
    bools = [lim for lim in spec.limits if criterion(lim)]
    panels = lims + ([None] if bools else [])
    if not panels:
        return None
    nr, nc = _grid(len(panels))
    fig, axes = plt.subplots(nr, nc, figsize=(4.6 * nc, 3.3 * nr), squeeze=False)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    for ax, lim in zip(axes.flat, panels):
        if lim is None:
            names = [b.kpi for b in bools]
            fails = [sum(1 for r in rows if not r.get(f"pass.{b.kpi}")) for b in bools]
            oks = [len(rows) - f for f in fails]
            y = np.arange(len(names))
            ax.barh(y, oks, color=PASS_COLOR, label="pass")
            ax.barh(y, fails, left=oks, color=FAIL_COLOR, label="fail")
            ax.set_yticks(y, [b.describe() for b in bools], fontsize=8)
            ax.set_xlabel("cases")
            ax.set_title("pass/fail criteria")
            ax.legend(fontsize=8, loc="lower right")
            continue
        vals = np.array([r[lim.kpi] for r in rows if _num(r.get(lim.kpi))], dtype=float)
        missing = len(rows) - len(vals)
        if len(vals):
            lo = min(vals.min(), lim.min if lim.min is not None else vals.min())
            hi = max(vals.max(), lim.max if lim.max is not None else vals.max())
            bins = _edges_on_limit(lo, hi, lim)
            ok = np.array([lim.passes(v) for v in vals])
            ax.hist([vals[ok], vals[~ok]], bins=bins, stacked=True, color=[PASS_COLOR, FAIL_COLOR],
                    label=["pass", "fail"])
        _limit_lines(ax, lim, vertical=True)
        share = sum(1 for r in rows if r.get(f"pass.{lim.kpi}")) / max(1, len(rows))
        ax.set_title(f"{lim.kpi}\n{lim.describe()}: yield {_pct(share)}" + (f", {missing} n/a" if missing else ""), fontsize=9)
        ax.set_ylabel("cases")
        ax.legend(fontsize=8)
    fig.suptitle(f"{spec.name}: KPI distributions (dashed = limits)", fontsize=11)
    fig.tight_layout()
    return _fig_png(fig)


def fig_gear_pairs(spec: CampaignSpec, rows) -> bytes | None:
    import matplotlib.pyplot as plt

    gps = sorted({r["gear_pair"] for r in rows})
    if not gps:
        return None
    cols = ["all limits"] + [lim.kpi for lim in spec.limits]
    mat = np.zeros((len(gps), len(cols)))
    for i, gp in enumerate(gps):
        sub = [r for r in rows if r["gear_pair"] == gp]
        mat[i, 0] = sum(1 for r in sub if r["pass"]) / len(sub)
        for j, lim in enumerate(spec.limits, 1):
            mat[i, j] = sum(1 for r in sub if r.get(f"pass.{lim.kpi}")) / len(sub)
    fig, ax = plt.subplots(figsize=(1.1 * len(cols) + 2.5, 0.55 * len(gps) + 2.2))
    # 80-100 % spread over the whole colour scale: 95 % and 100 % must look different
    im = ax.imshow(mat, cmap="RdYlGn", vmin=0.8, vmax=1.0, aspect="auto")
    for i in range(len(gps)):
        for j in range(len(cols)):
            v = 100 * mat[i, j]
            txt = f"{v:.0f}" if v in (0.0, 100.0) else f"{v:.1f}"
            ax.text(j, i, txt, ha="center", va="center", fontsize=9,
                    color="white" if mat[i, j] < 0.84 else "black")
    counts = {gp: sum(1 for r in rows if r["gear_pair"] == gp) for gp in gps}
    ax.set_yticks(range(len(gps)), [f"{gp}  (n={counts[gp]})" for gp in gps])
    ax.set_xticks(range(len(cols)), cols, rotation=35, ha="right", fontsize=8)
    ax.set_title(f"{spec.name}: yield per gear pair and limit (%)", fontsize=11)
    fig.colorbar(im, ax=ax, fraction=0.03, label="yield (≤ 0.8 dark red)", extend="min")
    fig.tight_layout()
    return _fig_png(fig)


def fig_scatter(spec: CampaignSpec, rows, lim: Limit, params: list[str]) -> bytes | None:
    import matplotlib.pyplot as plt

    if not params:
        return None
    nr, nc = _grid(len(params), 4)
    fig, axes = plt.subplots(nr, nc, figsize=(3.6 * nc, 2.9 * nr), squeeze=False)
    for ax in axes.flat[len(params):]:
        ax.set_visible(False)
    ok = [r for r in rows if _num(r.get(lim.kpi)) and r.get(f"pass.{lim.kpi}")]
    bad = [r for r in rows if _num(r.get(lim.kpi)) and not r.get(f"pass.{lim.kpi}")]
    for ax, p in zip(axes.flat, params):
        for sub, c, lab in ((ok, PASS_COLOR, "pass"), (bad, FAIL_COLOR, "fail")):
            if sub:
                ax.scatter([r[p] for r in sub], [float(r[lim.kpi]) for r in sub], s=9, c=c, alpha=0.7,
                           label=lab, edgecolors="none")
        _limit_lines(ax, lim, vertical=False)
        ax.set_xlabel(p, fontsize=8)
        ax.tick_params(labelsize=7)
    axes.flat[0].set_ylabel(lim.kpi, fontsize=8)
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"{lim.kpi} against each varied parameter ({lim.describe()})", fontsize=11)
    fig.tight_layout()
    return _fig_png(fig)


def fig_failure_map(spec: CampaignSpec, rows, params: list[str]) -> bytes | None:
    import matplotlib.pyplot as plt

    cats = [c for c in categorical_params(spec) if c in (rows[0] if rows else {})]
    panels = [("cat", c) for c in cats] + [("num", p) for p in params]
    if not panels or not rows:
        return None
    nr, nc = _grid(len(panels), 4)
    fig, axes = plt.subplots(nr, nc, figsize=(3.6 * nc, 2.7 * nr), squeeze=False)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    overall = 1.0 - sum(1 for r in rows if r["pass"]) / len(rows)
    for ax, (kind, p) in zip(axes.flat, panels):
        if kind == "cat":
            keys = sorted({str(r[p]) for r in rows})
            cat_rate = [1 - np.mean([r["pass"] for r in rows if str(r[p]) == k]) for k in keys]
            ax.bar(range(len(keys)), cat_rate, color=FAIL_COLOR)
            ax.set_xticks(range(len(keys)), keys, fontsize=7, rotation=30 if len(keys) > 4 else 0)
        else:
            x = np.array([float(r[p]) for r in rows])
            fail = np.array([not r["pass"] for r in rows], dtype=float)
            lo, hi = _param_range(spec, p, x)
            edges = np.linspace(lo, hi, 9) if hi > lo else np.array([lo - 0.5, hi + 0.5])
            idx = np.clip(np.digitize(x, edges) - 1, 0, len(edges) - 2)
            counts = np.array([np.sum(idx == b) for b in range(len(edges) - 1)])
            rate = np.array([fail[idx == b].mean() if counts[b] else 0.0 for b in range(len(edges) - 1)])
            ax.bar(edges[:-1], np.where(counts > 0, 1.0, 0.0), width=np.diff(edges), align="edge",
                   color="#e8f1f8", edgecolor="white")  # bins with cases: light background
            ax.bar(edges[:-1], rate, width=np.diff(edges), align="edge", color=FAIL_COLOR, edgecolor="white")
            if len(rows) <= 400:
                for b in range(len(edges) - 1):
                    if counts[b]:
                        ax.text((edges[b] + edges[b + 1]) / 2, 1.01, str(counts[b]), ha="center", va="bottom", fontsize=6)
        ax.axhline(overall, color="k", ls=":", lw=1)
        ax.set_ylim(0, 1.05)
        ax.set_xlabel(p, fontsize=8)
        ax.tick_params(labelsize=7)
    axes.flat[0].set_ylabel("failure rate", fontsize=8)
    fig.suptitle(f"{spec.name}: failure rate over each parameter's range (dotted = overall {_pct(overall)})",
                 fontsize=11)
    fig.tight_layout()
    return _fig_png(fig)


def _param_range(spec: CampaignSpec, key: str, x: np.ndarray) -> tuple[float, float]:
    """The parameter's spec range where it is absolute, else the drawn values' range."""
    p = spec.param(key)
    if p is not None and not p.dist.of_nominal:
        if p.dist.kind in ("uniform", "integers"):
            return float(p.dist.values[0]), float(p.dist.values[1])
        if p.dist.kind == "normal" and p.dist.bounds:
            return p.dist.bounds
    return float(x.min()), float(x.max())


def sensitivity(spec: CampaignSpec, rows, params: list[str]) -> dict[str, dict[str, float]]:
    """Spearman rank correlation of each limited numeric KPI with each varied parameter."""
    from scipy.stats import spearmanr

    out: dict[str, dict[str, float]] = {}
    for lim in spec.limits:
        if lim.equals is not None:
            continue
        sub = [r for r in rows if _num(r.get(lim.kpi))]
        if len(sub) < 3:
            continue
        y = [float(r[lim.kpi]) for r in sub]
        out[lim.kpi] = {}
        for p in params:
            x = [float(r[p]) for r in sub]
            if len(set(x)) < 2 or len(set(y)) < 2:
                out[lim.kpi][p] = math.nan
                continue
            out[lim.kpi][p] = float(spearmanr(x, y).statistic)
    return out


# ----------------------------------------------------------------------------------------------
_CSS = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1400px;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.5em}td,th{border:1px solid #ccc;padding:3px 8px;font-size:13px}
th{background:#f0f0f0}td.num{text-align:right}code{font-size:12px}.bad{color:#c0392b;font-weight:600}
.ok{color:#1e8449}img{max-width:100%;border:1px solid #ddd;margin:.3em 0 1.2em}h2{margin-top:1.6em}"""


def _table(head: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    th = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    trs = "".join("<tr>" + "".join(c if c.startswith("<td") else f"<td>{c}</td>" for c in row) + "</tr>"
                  for row in body)
    return f"<table><tr>{th}</tr>{trs}</table>"


def write_report(spec: CampaignSpec, rows: Sequence[dict[str, Any]], summary: dict[str, Any], out: Path) -> Path:
    """Write ``out/report.html`` (self-contained) and the figures under ``out/report/``."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    rows = sorted(rows, key=lambda r: r["case_id"])
    figdir = out / "report"
    figdir.mkdir(parents=True, exist_ok=True)
    params = numeric_params(spec, rows)
    figs: list[tuple[str, str, bytes]] = []

    def add(name: str, title: str, png: bytes | None) -> None:
        if png:
            (figdir / f"{name}.png").write_bytes(png)
            figs.append((name, title, png))

    if rows:
        add("histograms", "KPI distributions with the limits", fig_histograms(spec, rows))
        add("gear_pairs", "Yield per gear pair and limit", fig_gear_pairs(spec, rows))
        add("failure_map", "Failure map: failure rate over each parameter's range", fig_failure_map(spec, rows, params))
        for lim in spec.limits:
            if lim.equals is None:
                add(f"scatter_{lim.kpi}", f"{lim.kpi} against the parameters", fig_scatter(spec, rows, lim, params))

    h = [f"<!doctype html><html><head><meta charset='utf-8'><title>Campaign {html.escape(spec.name)}</title>"
         f"<style>{_CSS}</style></head><body>"]
    h.append(f"<h1>Campaign <code>{html.escape(spec.name)}</code></h1>")
    if spec.description:
        h.append(f"<p>{html.escape(spec.description)}</p>")
    y = summary["yield"]
    h.append(f"<p><b>{summary['completed']}</b> of {summary['cases']} cases, {summary['errors']} raised"
             + (f", <span class='bad'>{summary['missing']} missing (<code>--resume</code>)</span>" if summary["missing"] else "")
             + f". Yield within every limit: <b>{_pct(y)}</b>. Spec <code>{html.escape(spec.source)}</code>,"
             f" seed {spec.seed}.</p>")
    ex = summary.get("execution") or {}
    if ex.get("cases_run"):
        h.append(f"<p>Ran {ex['cases_run']} cases on {ex['workers']} worker(s) ({html.escape(str(ex['scheduler']))}) in "
                 f"{ex['wall_s']:.1f} s ({ex['cases_per_s']:.2f} cases/s; scheduling overhead {_pct(ex['overhead_fraction'])}).</p>")
    h.append("<h2>Yield per limit</h2>")
    h.append(_table(["limit", "yield", "failed", "target", ""], [
        [f"<code>{html.escape(lim['limit'])}</code>", f"<td class='num'>{_pct(lim['yield'])}</td>",
         f"<td class='num'>{lim['failed']}</td>", f"<td class='num'>{_pct(lim['target_yield'])}</td>",
         "<span class='ok'>met</span>" if lim["met"] else "<span class='bad'>not met</span>"]
        for lim in summary["limits"]]))
    h.append("<h2>Yield per gear pair</h2>")
    h.append(_table(["gear pair", "cases", "yield", "errors"] + [lim.kpi for lim in spec.limits], [
        [gp, f"<td class='num'>{d['cases']}</td>", f"<td class='num'>{_pct(d['yield'])}</td>",
         f"<td class='num'>{d['errors']}</td>"] + [f"<td class='num'>{_pct(v)}</td>" for v in d["limits"].values()]
        for gp, d in summary["per_gear_pair"].items()]))
    for name, title, png in figs:
        h.append(f"<h2>{html.escape(title)}</h2>")
        h.append(f"<img alt='{html.escape(name)}' src='data:image/png;base64,{base64.b64encode(png).decode()}'>")
        if name == "failure_map":
            sens = sensitivity(spec, rows, params)
            if sens:
                h.append("<h2>Sensitivity (Spearman rank correlation, KPI vs parameter)</h2>")
                body = []
                for kpi, d in sens.items():
                    cells = []
                    for p in params:
                        v = d.get(p, math.nan)
                        strong = abs(v) >= 0.3 if math.isfinite(v) else False
                        txt = "—" if not math.isfinite(v) else f"{v:+.2f}"
                        cells.append(f"<td class='num'>{'<b>' + txt + '</b>' if strong else txt}</td>")
                    body.append([f"<code>{kpi}</code>"] + cells)
                h.append(_table(["KPI"] + params, body))
    h.append("<h2>Worst cases per KPI</h2>")
    body = []
    for kpi, items in summary["worst"].items():
        for it in items:
            v = it["value"]
            body.append([f"<code>{kpi}</code>", f"<td class='num'>{it['case_id']}</td>",
                         f"<td class='num'>{(f'{v:.4g}' if _num(v) else html.escape(str(v)))}</td>",
                         "<span class='ok'>pass</span>" if it["pass"] else "<span class='bad'>fail</span>",
                         f"<code>{html.escape(it['reproduce'])}</code>"])
    h.append(_table(["KPI", "case", "value", "", "reproduce (append --out DIR)"], body))
    if summary["error_examples"]:
        h.append("<h2>Cases that raised</h2>")
        h.append(_table(["case", "error", "reproduce"], [
            [str(e["case_id"]), html.escape(e["error"]), f"<code>{html.escape(e['reproduce'])}</code>"]
            for e in summary["error_examples"]]))
    h.append("<h2>Parameters</h2>")
    h.append(_table(["key", "distribution"], [[f"<code>{html.escape(k)}</code>", html.escape(v)]
                                               for k, v in summary["parameters"].items()]))
    h.append("<p>Full table: <code>results.parquet</code> / <code>results.csv</code>; summary: "
             "<code>summary.json</code>.</p></body></html>")
    path = out / "report.html"
    path.write_text("\n".join(h), encoding="utf-8")
    return path
