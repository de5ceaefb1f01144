"""``stride view CLIP [PREDICTION ...]``: one self-contained HTML page to look at a prediction.

The page shows the clip's skeleton in 3D (three.js, bundled in this package: nothing is fetched
from the network) on its own root (the reference) and on each predicted trajectory, every path
on the ground and in a top view, and for the current frame each prediction's error (horizontal
distance of its centre of mass from the reference's), its uncertainty and the foot contacts
(the reference's, detected from its feet, and a network's learned contact probabilities);
play / pause / scrub / speed.  ``--serve`` serves it on localhost.

Predictions are trajectory files written by ``stride predict`` (``.csv``, ``.json``, ``.npz``)
or predicted motion files (``.bvh``, ``.fbx``, ``.glb``: their own root is the prediction).  With none,
the page shows the default method's prediction, computed on the spot.

Pages are built from :func:`page_data` (plain JSON: lengths in mm as integers, 100 Hz) by
:func:`render_html`.  ``assets="inline"`` puts three.js and the viewer's application in the page;
``assets=PATH`` refers to a shared script beside it (:func:`assets_script`; ``stride evaluate
--report`` writes one per report, so that a report with hundreds of clips does not carry hundreds
of copies of either).
"""
from __future__ import annotations

import base64
import json
import os
from functools import lru_cache
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
THREE_FILE = HERE / "three.module.min.js"
COLORS = ("#ff8c1a", "#3aa0ff", "#5cd65c", "#e64ce6", "#ffd11a", "#ff4d4d")
TRAJECTORY_SUFFIXES = (".csv", ".json", ".npz")


# ----------------------------------------------------------------------------- data
def _mm(a: np.ndarray) -> list:
    return np.round(np.asarray(a, dtype=np.float64) * 10.0).astype(np.int64).reshape(-1).tolist()


def _round(a, nd=2) -> list:
    return np.round(np.asarray(a, dtype=np.float64), nd).reshape(-1).tolist()


def _resample(values: np.ndarray, times: np.ndarray, n: int, fps: float) -> np.ndarray:
    t = np.arange(n) / fps
    values = np.asarray(values, dtype=np.float64).reshape(len(times), -1)
    return np.stack([np.interp(t, times, values[:, k]) for k in range(values.shape[1])], axis=1)


def load_prediction(path: str | os.PathLike, clip) -> dict:
    """A prediction for :func:`page_data`: ``{"label", "pelvis", "cm", "uncertainty", "contact"}``
    (cm, canonical, at the clip's frames) from a trajectory file of ``stride predict`` or from a
    predicted motion file (its own root)."""
    from stride.features import load_clip

    path = Path(path)
    suffix = path.suffix.lower()
    n, fps = clip.n_frames, clip.fps
    if suffix in TRAJECTORY_SUFFIXES:
        if suffix == ".csv":
            with open(path) as f:
                header = f.readline().strip().split(",")
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
            cols = {h: data[:, i] for i, h in enumerate(header)}
            label = path.stem
        elif suffix == ".json":
            doc = json.loads(path.read_text())
            cols = {k: np.asarray(v, dtype=np.float64) for k, v in doc.items() if isinstance(v, list)}
            label = f"{path.stem} ({doc.get('method', '?')})"
        else:
            with np.load(path) as z:
                cols = {k: z[k] for k in z.files if z[k].ndim == 1}
            label = path.stem
        need = [f"{w}_{a}_cm" for w in ("pelvis", "com") for a in "xyz"] + ["time_s"]
        missing = [c for c in need if c not in cols]
        if missing:
            raise ValueError(f"{path}: not a stride trajectory file (missing columns {', '.join(missing)})")
        times = cols["time_s"]

        def get(names):
            return _resample(np.stack([cols[c] for c in names], axis=1), times, n, fps)

        unc = [c for c in ("uncertainty_forward_cm_per_frame", "uncertainty_lateral_cm_per_frame",
                           "uncertainty_height_cm") if c in cols]
        return {"label": label,
                "pelvis": get([f"pelvis_{a}_cm" for a in "xyz"]), "cm": get([f"com_{a}_cm" for a in "xyz"]),
                "uncertainty": get(unc) if len(unc) == 3 else None,
                "contact": get(["contact_left", "contact_right"]) if "contact_left" in cols else None}
    other = load_clip(path, fps=fps)
    from stride import skeleton as sk

    k = min(n, other.n_frames)
    pelvis, cm = np.repeat(other.joints[-1:, sk.PELVIS], n, 0), np.repeat(other.com[-1:], n, 0)
    pelvis[:k], cm[:k] = other.joints[:k, sk.PELVIS], other.com[:k]
    return {"label": path.name, "pelvis": pelvis, "cm": cm, "uncertainty": None, "contact": None}


def from_trajectory(traj, label: str | None = None) -> dict:
    """A prediction for :func:`page_data` from a :class:`~stride.prediction.core.Trajectory`."""
    return {"label": label or traj.method, "pelvis": traj.pelvis, "cm": traj.com,
            "uncertainty": traj.uncertainty, "contact": traj.contact_prob}


def page_data(clip, predictions: list[dict], title: str = "") -> dict:
    """Everything the page shows, as JSON-ready lists (see the module doc)."""
    from stride import skeleton as sk
    from stride.feet.contacts import clean_contacts, detect_contacts

    n = clip.n_frames
    ref_com = clip.com
    feet = clip.joints[:, list(sk.FEET)]
    contacts = clean_contacts(detect_contacts(feet, clip.fps, floor=clip.floor), fps=clip.fps)
    # per foot: ankle or toe down
    ref_contact = np.stack([contacts[:, 0] | contacts[:, 1], contacts[:, 2] | contacts[:, 3]], axis=1)
    preds = []
    for i, p in enumerate(predictions):
        pelvis = np.asarray(p["pelvis"], dtype=np.float64)[:n]
        cm = np.asarray(p["cm"], dtype=np.float64)[:n]
        if len(pelvis) != n:
            raise ValueError(f"prediction {p['label']!r} has {len(pelvis)} frames, the clip {n}")
        err = np.linalg.norm((cm - ref_com)[:, [0, 2]], axis=1)
        preds.append({"label": p["label"], "color": COLORS[i % len(COLORS)], "pelvis": _mm(pelvis), "cm": _mm(cm),
                      "error_cm": _round(err, 1),
                      "uncertainty": None if p.get("uncertainty") is None else _round(p["uncertainty"], 2),
                      "contact": None if p.get("contact") is None else _round(p["contact"], 2),
                      "final_error_cm": round(float(err[-1]), 1),
                      "mean_error_cm": round(float(err.mean()), 1)})
    return {"title": title or clip.name, "fps": clip.fps, "frames": n, "floor_mm": int(round(clip.floor * 10)),
            "joint_names": list(sk.CANONICAL_JOINTS), "parents": list(sk.PARENTS),
            "feet": list(sk.FEET), "joints": _mm(clip.joints), "cm": _mm(ref_com),
            "contact": ref_contact.astype(int).reshape(-1).tolist(),
            "leg_cm": round(clip.leg, 1), "units": clip.units, "predictions": preds}


# ----------------------------------------------------------------------------- HTML
ASSETS_FILE = "stride-viewer.js"
"""The shared assets script of report pages (:func:`assets_script`), written once per report."""
_LOADER = """<script type="module">
try {
  document.head.insertAdjacentHTML("beforeend", "<style>" + window.STRIDE_CSS + "</style>");
  await import("data:text/javascript;base64," + window.STRIDE_APP);
} catch (e) {
  document.body.textContent = "stride view: the viewer (%s, beside this page) did not load: " + e;
}
</script>""" % ASSETS_FILE


@lru_cache(maxsize=1)
def three_base64() -> str:
    """three.js (the package's one minified module build) as base64, for a ``data:`` import."""
    return base64.b64encode(THREE_FILE.read_bytes()).decode("ascii")


def _asset(name: str) -> str:
    return (HERE / name).read_text(encoding="utf-8")


def assets_script() -> str:
    """The classic script report pages share (:data:`ASSETS_FILE`): three.js and the viewer's
    application as base64 (each imported as a ``data:`` module by the page, since a module script
    does not load from ``file://``) and its style sheet."""
    app = base64.b64encode(_asset("viewer.js").encode("utf-8")).decode("ascii")
    return (f'window.STRIDE_THREE = "{three_base64()}";\nwindow.STRIDE_APP = "{app}";\n'
            f"window.STRIDE_CSS = {json.dumps(_asset('viewer.css'))};\n")


def render_html(data: dict, assets: str = "inline") -> str:
    """The page for :func:`page_data` ``data``.  ``assets``: ``"inline"`` (one self-contained page:
    three.js, the application and its style in it) or the relative URL of an
    :func:`assets_script` file that pages share (the page then holds only its data)."""
    payload = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    if assets == "inline":
        parts = {"{{STYLE}}": f"<style>\n{_asset('viewer.css')}</style>",
                 "{{ASSETS}}": f'<script>window.STRIDE_THREE = "{three_base64()}";</script>',
                 "{{APP}}": f'<script type="module">\n{_asset("viewer.js")}\n</script>'}
    else:
        parts = {"{{STYLE}}": "", "{{ASSETS}}": f'<script src="{assets}"></script>', "{{APP}}": _LOADER}
    html = _asset("template.html").replace("{{TITLE}}", _escape(data.get("title", "stride")))
    for key, value in parts.items():
        html = html.replace(key, value)
    return html.replace("{{DATA}}", payload)


def _escape(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def write_page(path: str | os.PathLike, data: dict, assets: str = "inline") -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render_html(data, assets), encoding="utf-8")
    return path


def view(clip_path, predictions=(), out=None, method: str | None = None, mapping=None, units=None, up=None,
         floor: float = 0.0) -> Path:
    """Write the viewer page of ``clip_path`` with ``predictions`` (files); returns its path.

    With no predictions, ``method`` (default: the default method) is run on the clip.
    """
    from stride.features import load_clip

    clip_path = Path(clip_path)
    clip = load_clip(clip_path, fps=100.0, mapping=mapping, units=units, up=up, floor=floor)
    preds = [load_prediction(p, clip) for p in predictions]
    if not preds or method:
        from stride.prediction.core import DEFAULT_METHOD, predict

        m = method or DEFAULT_METHOD
        preds.insert(0, from_trajectory(predict(clip, method=m), label=m))
    out = Path(out) if out else Path(clip_path.stem + "_view.html")
    if out.suffix.lower() != ".html":
        out = out / f"{clip_path.stem}.html"
    return write_page(out, page_data(clip, preds, title=clip_path.name))


def serve(path: Path, host: str = "127.0.0.1", port: int = 8000) -> None:  # pragma: no cover - interactive
    """Serve one page on ``host:port`` until interrupted."""
    import http.server

    body = Path(path).read_bytes()

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            if self.path.split("?")[0] not in ("/", "/" + Path(path).name):
                self.send_error(404)
                return
            self.send_response(200)
            self.send_header("Content-Type", "text/html; charset=utf-8")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    with http.server.ThreadingHTTPServer((host, port), Handler) as httpd:
        print(f"serving {path} on http://{host}:{httpd.server_address[1]}/ (Ctrl-C to stop)")
        httpd.serve_forever()


def register_cli(sub) -> None:
    from stride import skeleton as sk

    p = sub.add_parser("view", help="write (and serve) an HTML page showing a clip and its predicted trajectories")
    p.add_argument("clip", help="the motion file (BVH, FBX or glTF)")
    p.add_argument("predictions", nargs="*",
                   help="trajectory files of `stride predict` (.csv/.json/.npz) or predicted .bvh/.fbx/.glb files; "
                        "none: the default method is run")
    p.add_argument("-o", "--out", help="the .html file to write (default: CLIP_view.html here)")
    p.add_argument("--method", help="also run this method on the clip (fusion, unet, cnn, unet-rwi, foot-locking)")
    p.add_argument("--serve", action="store_true", help="serve the page on localhost after writing it")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--mapping", help="joint mapping file (TOML/JSON) for unknown rigs")
    p.add_argument("--units", choices=list(sk.UNITS_CM), help="override the detected length unit")
    p.add_argument("--up", choices=["y", "z"], help="override the detected up axis")
    p.add_argument("--floor", type=float, default=0.0, help="floor height in file units (default 0)")

    def run(args) -> int:
        page = view(args.clip, args.predictions, args.out, args.method, args.mapping, args.units, args.up, args.floor)
        print(f"wrote {page} ({page.stat().st_size / 1e6:.1f} MB)")
        if args.serve:
            try:
                serve(page, args.host, args.port)
            except KeyboardInterrupt:
                pass
        return 0

    p.set_defaults(func=run)


def report_pages(records: list[dict], methods, report: str | os.PathLike) -> list[str]:
    """One viewer page per evaluated clip in ``report/viewer/`` (sharing one :data:`ASSETS_FILE`), for
    ``stride evaluate --report``; returns the report's Markdown lines linking them.

    ``records``: :func:`stride.evaluation.report.evaluate_files` records (each method's predicted CM,
    aligned at the first frame); the pose is read again from each record's file.
    """
    from stride.features import DEFAULT_FPS, load_clip

    folder = Path(report) / "viewer"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / ASSETS_FILE).write_text(assets_script(), encoding="utf-8")
    lines = ["", "## Viewer (one page per clip: the skeleton on its own root and on each method's path)", ""]
    for r in records:
        if "error" in r or "path" not in r:
            continue
        try:
            clip = load_clip(r["path"], fps=DEFAULT_FPS)
        except Exception as e:  # the clip was read once already; say so rather than stop the report
            lines.append(f"- {r['file']}: no viewer ({type(e).__name__}: {e})")
            continue
        preds = [{"label": m, "cm": r["pred_com"][m], "pelvis": np.asarray(r["pred_com"][m]) - clip.com_offset,
                  "uncertainty": None, "contact": None} for m in methods if m in r.get("pred_com", {})]
        name = f"{Path(r['file']).stem}.html"
        write_page(folder / name, page_data(clip, preds, title=r["file"]), assets=ASSETS_FILE)
        lines.append(f"- [{r['file']}](viewer/{name})")
    return lines + [""]
