"""Turn a run directory into one self-contained HTML page (images and the video embedded; opens offline).

For each iteration the page shows the three marked images, the decision with its marker labels, the
reasoner's rationale, what the identity check changed in Stage 1's points, the 3-D target, the
outcome as each judge saw it and the timings; at the top, the run's settings and result (who scored
it, and both judges' verdicts), and the episode video (``episode.mp4``, embedded as a data URL when
it is small enough, else linked beside the page).
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from pathlib import Path
from typing import Any

from PIL import Image

from skillpoint.types import IMAGE_NAMES
from skillpoint.vlm.secrets import scrub_env

VIDEO_EMBED_MAX_BYTES = 8_000_000
"""Videos up to this size are embedded in the page; larger ones are linked (``episode.mp4``)."""

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,sans-serif;margin:24px;color:#1b1f24;background:#f6f7f9}
h1{font-size:22px;margin:0 0 4px} h2{font-size:17px;margin:0 0 8px}
.meta,.step{background:#fff;border:1px solid #d8dde3;border-radius:8px;padding:14px 16px;margin:0 0 16px}
.imgs{display:flex;gap:8px;flex-wrap:wrap} .imgs figure{margin:0} .imgs img{width:300px;border-radius:4px}
figcaption{font-size:12px;color:#57606a;text-align:center}
.ok{color:#1a7f37;font-weight:600} .bad{color:#cf222e;font-weight:600} .skip{color:#6e7781;font-weight:600}
table{border-collapse:collapse;font-size:13px}
td,th{padding:2px 10px 2px 0;text-align:left;vertical-align:top}
code,pre{font-family:ui-monospace,Menlo,monospace;font-size:12px} pre{white-space:pre-wrap;margin:6px 0}
details summary{cursor:pointer;color:#0969da}
"""


def _data_url(path: Path, width: int = 420) -> str:
    with Image.open(path) as img:
        img = img.convert("RGB")
        if img.width > width:
            img = img.resize((width, round(img.height * width / img.width)), Image.LANCZOS)
        buf = io.BytesIO()
        img.save(buf, format="JPEG", quality=85)
    return "data:image/jpeg;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _outcome_class(outcome: str | None) -> str:
    return {"success": "ok", "skipped": "skip"}.get(outcome or "", "bad")


def _perturbation(p: dict[str, Any]) -> str:
    """One line of what the pointing-error model did to a name, e.g. ``left shaft: 12 px off``."""
    if p.get("uv") is None:
        return f"{p['label']}: {p['what']}"
    (u0, v0), (u, v) = p["true_uv"], p["uv"]
    off = f"{math.hypot(u - u0, v - v0):.0f} px off"
    if p.get("what") == "confused":
        return f"{p['label']}: on the {p['source']}, {off}"
    return f"{p['label']}: {off}"


def _step_html(step_dir: Path) -> str:
    rec = _read_json(step_dir / "decision.json") or {}
    summary = rec if "outcome" in rec else {**rec, **(rec.get("summary") or {})}
    decision = rec.get("decision") if isinstance(rec.get("decision"), dict) else None
    outcome = summary.get("outcome")
    esc = html.escape
    figs = []
    for name in IMAGE_NAMES:
        for candidate in (step_dir / f"marked_{name}.png", step_dir / f"raw_{name}.png"):
            if candidate.is_file():
                img = f'<img alt="{name}" src="{_data_url(candidate)}">'
                figs.append(f"<figure>{img}<figcaption>{name}</figcaption></figure>")
                break
    if decision:
        what = f"<code>{esc(str(decision.get('skill')))}</code>"
        for role in ("object", "target"):
            if decision.get(f"{role}_id") is not None:
                marker, label = esc(str(decision[f"{role}_id"])), esc(str(decision.get(f"{role}_label")))
                what += f" {role} <b>{marker}</b> ({label})"
        rationale = esc(str(decision.get("rationale") or ""))
    else:
        what, rationale = "<i>no valid decision</i>", ""
    rows = (
        [("before this step, the world", esc(str(summary["disturbance"])))]
        if summary.get("disturbance")
        else []
    )
    if summary.get("camera_registration"):
        rows.append(("camera", esc(str(summary["camera_registration"]["summary"]))))
    rows += [
        ("decision", what),
        ("rationale", rationale),
        ("outcome", f'<span class="{_outcome_class(outcome)}">{esc(str(outcome))}</span>'),
    ]
    if summary.get("approach"):
        rows.append(("approach", esc(str(summary["approach"]))))
    if summary.get("closer_look"):
        rows.append(("closer look", esc(str(summary["closer_look"]["note"]))))
    if summary.get("judge_looked_again"):
        n = int(summary["judge_looked_again"])
        rows.append(("judge", f"the first reading could not tell: looked again {n}x"))
    if summary.get("error"):
        rows.append(("what happened", esc(str(summary["error"]))))
    if summary.get("target_world"):
        rows.append(("3-D target (m)", esc(", ".join(f"{v:.3f}" for v in summary["target_world"]))))
    if summary.get("missing"):
        rows.append(("not found by the pointer", esc(", ".join(f"{i}: {n}" for i, n in summary["missing"]))))
    noise = [p for p in summary.get("pointing_error") or [] if p.get("image") == "current"]
    if noise:
        rows.append(("pointing error (current image)", esc("; ".join(_perturbation(p) for p in noise))))
    checks = summary.get("identity") or []
    if checks:
        rows.append(
            (
                "identity check",
                "<br>".join(esc(f"{c['image']}: {c['label']} {c['action']}: {c['reason']}") for c in checks),
            )
        )
    judges = summary.get("judges") or {}
    if len(judges) > 1 or (judges and "observed" not in judges):
        rows.append(
            (
                "judges",
                "<br>".join(
                    f'{esc(name)}: <span class="{"ok" if o.get("success") else "bad"}">'
                    f"{esc(str(o.get('note')))}</span>"
                    for name, o in judges.items()
                ),
            )
        )
    if summary.get("seen_after"):
        rows.append(("seen after the skill", esc(str(summary["seen_after"]))))
    timings = summary.get("timings_s") or {}
    if timings:
        rows.append(("timings (s)", esc(", ".join(f"{k} {v:.2f}" for k, v in timings.items()))))
    if summary.get("tokens"):
        rows.append(("tokens", esc(json.dumps(summary["tokens"]))))
    table = "".join(f"<tr><th>{k}</th><td>{v}</td></tr>" for k, v in rows)
    prompt = (step_dir / "prompt.txt").read_text() if (step_dir / "prompt.txt").is_file() else ""
    responses = _read_json(step_dir / "responses.json") or []
    raw = "\n\n".join(str(r.get("response", "")) for r in responses if isinstance(r, dict))
    attempts = "\n\n".join(summary.get("attempts") or [])
    extra = ""
    if prompt:
        extra += f"<details><summary>prompt</summary><pre>{esc(prompt)}</pre></details>"
    if raw.strip():
        extra += f"<details><summary>raw model responses</summary><pre>{esc(raw)}</pre></details>"
    if attempts.strip():
        extra += f"<details><summary>rejected attempts</summary><pre>{esc(attempts)}</pre></details>"
    iteration = int(summary.get("iteration", 0))  # steps/ count from 000, the page from 1
    return (
        f'<div class="step"><h2>Iteration {iteration + 1} '
        f"<small>(steps/{iteration:03d}/)</small></h2>"
        f'<div class="imgs">{"".join(figs)}</div><table>{table}</table>{extra}</div>'
    )


def render_report(run_dir: str | Path) -> Path:
    """Write ``report.html`` for a run directory and return its path."""
    run_dir = Path(run_dir)
    meta = _read_json(run_dir / "run.json") or {}
    episode = _read_json(run_dir / "episode.json")
    esc = html.escape
    if episode is None:
        status = '<span class="bad">incomplete: the run stopped before it ended</span>'
    else:
        ok = episode.get("success")
        status = (
            f'<span class="{"ok" if ok else "bad"}">{"success" if ok else "not assembled"}</span>'
            f" (ended by {esc(str(episode.get('ended_by')))} after {episode.get('iterations')} iterations)"
        )
        judged = episode.get("judged") or {}
        if episode.get("scored_by"):
            status += f"; scored by the {esc(str(episode['scored_by']))} judge"
        if judged:
            status += (
                " ("
                + ", ".join(f"{esc(k)}: {'assembled' if v else 'not assembled'}" for k, v in judged.items())
                + ")"
            )
        parts = episode.get("part_status") or {}
        if parts:
            status += "<br>" + ", ".join(
                f'{esc(k)}: <span class="{"ok" if v else "bad"}">{"seated" if v else "not seated"}</span>'
                for k, v in parts.items()
            )
    shown = {k: v if isinstance(v, str) else json.dumps(v) for k, v in meta.items() if v is not None}
    settings = "".join(
        f"<tr><th>{esc(str(k))}</th><td><code>{esc(v)}</code></td></tr>" for k, v in shown.items()
    )
    video = ""
    mp4 = run_dir / "episode.mp4"
    if mp4.is_file():
        # embedded (the page stands alone) unless it is too big for a page; then linked beside it
        src = (
            "data:video/mp4;base64," + base64.b64encode(mp4.read_bytes()).decode("ascii")
            if mp4.stat().st_size <= VIDEO_EMBED_MAX_BYTES
            else "episode.mp4"
        )
        video = f'<video src="{src}" controls width="480"></video>'

    steps = "".join(_step_html(d) for d in sorted((run_dir / "steps").glob("[0-9][0-9][0-9]")) if d.is_dir())
    title = f"skillpoint run: {esc(str(meta.get('task', '')))} seed {esc(str(meta.get('seed', '')))}"
    if meta.get("split"):  # which seeds it is from (skillpoint.seeds): train, dev or the sealed test
        title += f" ({esc(str(meta['split']))} split)"
    page = (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{title}</title><style>{_CSS}</style></head>"
        f"<body><div class='meta'><h1>{title}</h1><p>{status}</p><table>{settings}</table>{video}</div>"
        f"{steps or '<p>No iteration was recorded.</p>'}</body></html>"
    )
    path = run_dir / "report.html"
    path.write_text(scrub_env(page), encoding="utf-8")
    return path
