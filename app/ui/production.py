"""The Production tab: save the current inspection's settings as a plan (with its CAD), run a plan on
a loaded scan (its results kept, as `scanqc inspect --plan` keeps them) and see the plan's trends
(alarms by the Nelson rules, a chart per characteristic). The actions are plain functions (tested
without a browser); :class:`ProductionPanel` owns the tab's widgets and wires them to those."""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import plotly.graph_objects as go

from scanqc.app.requests import InspectOptions, InspectRequest
from scanqc.registration import ParameterError

# what belongs to one part or one screen, not to what is inspected: never kept in a plan
NOT_IN_A_PLAN = frozenset({"part", "operator", "range"})


def save_plan(folder: Path, name: str, cad, req: InspectRequest, callouts=()) -> Path:
    """The plan ``name`` (version raised when it exists) from the inspection's request, the CAD item's
    file (copied beside it) and the callouts placed ((name, CAD-frame point) pairs); returns the plan file."""
    from scanqc.app.production.plan import Callout, Plan, read_plan, write_plan
    from scanqc.app.requests import RequestError

    if not cad.path or not Path(cad.path).is_file():
        raise ParameterError(f"{cad.name} has no file to keep with the plan")
    d = Path(folder) / "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in name)
    d.mkdir(parents=True, exist_ok=True)
    f = d / "plan.json"
    version = read_plan(f).version + 1 if f.is_file() else 1
    cad_file = d / f"cad{Path(cad.path).suffix.lower()}"
    shutil.copyfile(cad.path, cad_file)
    options = InspectOptions(**req.model_dump(exclude={"init", *NOT_IN_A_PLAN}))
    try:
        plan = Plan(
            name=name,
            version=version,
            cad=cad_file.name,
            options=options,
            callouts=tuple(Callout(name=n, point=tuple(float(v) for v in p)) for n, p in callouts),
        )
    except Exception as exc:  # pydantic's ValidationError: the name's rules
        raise RequestError(f"plan name: {exc.errors()[0]['msg'] if hasattr(exc, 'errors') else exc}") from None
    write_plan(plan, f)
    return f


def plans(folder: Path) -> dict[str, Path]:
    """Saved plans by name."""
    from scanqc.app.production.plan import read_plan

    out = {}
    for f in sorted(Path(folder).glob("*/plan.json")):
        out[read_plan(f).name] = f
    return out


def run_plan(plan_file: Path, scan, db: Path, *, part: str | None = None, on_progress=None):
    """Inspect the scan item's file by the plan and keep its results; (result, summary)."""
    from scanqc.app.production.plan import read_plan
    from scanqc.app.production.run import inspect_part

    if not scan.path or not Path(scan.path).is_file():
        raise ParameterError(f"{scan.name} has no file to inspect")
    given = {"part": part} if part else {}
    r, summ, _ = inspect_part(
        read_plan(plan_file),
        plan_file,
        Path(scan.path),
        given=given,
        db=db,
        out=None,
        on_progress=on_progress or (lambda *a: None),
    )
    return r, summ


def plan_trends(db: Path, name: str) -> dict:
    from scanqc.app.production.store import ResultStore
    from scanqc.app.production.trends import trends

    return trends(ResultStore(db), name)


def trends_text(t: dict) -> str:
    """The plan's parts and characteristics, what is out of specification (rejected parts: not an SPC alarm,
    and said first) and what has SPC alarms."""
    labels = [p["label"] for p in t["parts"]]
    bad = [c for c in t["characteristics"] if c["out_of_spec"]]
    alarmed = [c for c in t["characteristics"] if c["alarms"]]
    lines = [
        f"**{t['plan']}**: {len(t['parts'])} parts, {len(t['characteristics'])} characteristics, "
        f"**{len(bad)} out of specification**, {len(alarmed)} with SPC alarms"
    ]
    for c in bad[:12]:
        lines.append(f"- **{c['name']}** out of specification on " + ", ".join(labels[k] for k in c["out_of_spec"]))
    for c in alarmed[:12]:
        rules = ", ".join(sorted({a["rule"] for a in c["alarms"]}))
        lines.append(f"- {c['name']}: {rules}")
    return "\n".join(lines)


@dataclass
class ProductionHandles:
    plan_name: object
    save_plan: object
    plan_sel: object
    run_plan: object
    trends_info: object
    trend_char: object
    trend_plot: object


def build_production(gui) -> ProductionHandles:
    gui.add_markdown(
        "A **plan** keeps the Inspect tab's settings and its CAD; running it on a scan keeps the part's "
        "results, and the plan's **trends** show every characteristic part by part (Nelson alarms)."
    )
    return ProductionHandles(
        plan_name=gui.add_text("Plan name", initial_value="", hint="default: the CAD's name"),
        save_plan=gui.add_button("Save as plan"),
        plan_sel=gui.add_dropdown("Plan", options=["-"], initial_value="-"),
        run_plan=gui.add_button("Run plan on the scan"),
        trends_info=gui.add_markdown(""),
        trend_char=gui.add_dropdown("Characteristic", options=["-"], initial_value="-"),
        trend_plot=gui.add_plotly(go.Figure(), aspect=0.6, visible=False),
    )


class ProductionPanel:
    """The Production tab of one workspace: plans from the Inspect tab's settings and their trends."""

    def __init__(self, ws, inspect) -> None:
        self.ws, self.inspect = ws, inspect
        self.h = h = build_production(ws.client.gui)
        self._trends: dict | None = None
        g = ws.guard
        h.save_plan.on_click(lambda e: g(self._save_plan))
        h.run_plan.on_click(lambda e: g(lambda: ws.run_job("plan", self._run_plan)))
        h.trend_char.on_update(lambda e: g(self._show_trend_chart))
        self._refresh_plans()

    @property
    def _plans_dir(self) -> Path:
        return self.ws.app.production_dir / "plans"

    @property
    def _db(self) -> Path:
        return self.ws.app.production_dir / "results"

    def _refresh_plans(self, select: str | None = None) -> None:
        names = list(plans(self._plans_dir)) or ["-"]
        self.h.plan_sel.options = names
        self.h.plan_sel.value = select if select in names else names[0]

    def _save_plan(self) -> None:
        st, ih = self.ws.state, self.inspect.h
        cad = st.by_name(ih.cad_sel.value)
        name = self.h.plan_name.value.strip() or Path(cad.name).stem
        marks = [(c.note, c.point) for c in st.callouts]
        f = save_plan(self._plans_dir, name, cad, self.inspect.request(), callouts=marks)
        self._refresh_plans(select=name)
        self.ws.notify(
            "Plan saved", f"{name}: the Inspect tab's settings, {cad.name} and {len(marks)} callout(s), in {f.parent}"
        )

    def _run_plan(self) -> None:
        """The plan on the chosen scan: its results kept, and the part shown (map, top line, tables) as its own
        inspection, under its own identity (typed, else the scan's name)."""
        name, ih, ws = self.h.plan_sel.value, self.inspect.h, self.ws
        f = plans(self._plans_dir).get(name)
        if f is None:
            raise ParameterError("save a plan first (Production: Save as plan)")
        scan = ws.state.by_name(ih.scan_sel.value)
        part = ih.report_fields["part"].value.strip() or None
        r, summ = run_plan(f, scan, self._db, part=part, on_progress=ws.say)
        cad = self._plan_cad(f)
        with ws.lock:
            old = ws.state.inspection_items
            ws.state.set_inspection(r, scan, cad)
            if r.ok:
                ws.state.move(scan, cad.T @ r.T_cad_scan)
        ih.report_fields["part"].value = summ["plan"]["part"]  # the report from Export is this part's
        self.inspect.present(
            r, scan, cad, old, part=summ["plan"]["part"], title=f"Plan {name}, part {summ['plan']['part']}"
        )
        self._show_trends(name)

    def _plan_cad(self, plan_file: Path):
        """The plan's CAD as an item: the loaded one with the same content, else its file loaded."""
        import hashlib

        from scanqc.app.production.plan import read_plan

        path = read_plan(plan_file).cad_path(plan_file)
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        for it in self.ws.state.items.values():
            if it.mesh is not None and it.path and Path(it.path).is_file():
                if hashlib.sha256(Path(it.path).read_bytes()).hexdigest() == digest:
                    return it
        return self.ws.files.load_file(str(path), name=f"{plan_file.parent.name}-{path.name}")

    def _show_trends(self, name: str) -> None:
        t = plan_trends(self._db, name)
        self._trends = t
        self.h.trends_info.content = trends_text(t)
        names = [c["name"] for c in t["characteristics"]]
        bad = [c["name"] for c in t["characteristics"] if c["out_of_spec"]]
        self.h.trend_char.options = names
        self.h.trend_char.value = bad[0] if bad else names[0]  # what is out of specification is shown first
        self._show_trend_chart()

    def _show_trend_chart(self) -> None:
        from scanqc.app.production.trends import figure

        t = self._trends
        if not t:
            return
        c = next((c for c in t["characteristics"] if c["name"] == self.h.trend_char.value), None)
        if c is not None:
            self.h.trend_plot.figure = figure(c, [p["label"] for p in t["parts"]])
            self.h.trend_plot.visible = True
