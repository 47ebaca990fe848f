"""The words of the experiment video: each case's delay and protocol as captioned, what each
controller is, the title card (the robot, the cases, how their protocols differ, what the marks
mean) and the end card (the run's Table 1 numbers)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from needlebot.experiment.assemble import CaseSetup
from needlebot.experiment.spec import ExperimentConfig
from needlebot.experiment.words import controller_text, delay_mode, delay_model_text

if TYPE_CHECKING:  # pragma: no cover
    from needlebot.experiment.result import CaseResult
    from needlebot.render import CardText

ROBOT_TEXT = (
    "The robot: a CT-guided biopsy needle positioner with 4 motors. Two stacked blocks, each "
    "moved in x and y by its own motor and lead screw, hold the needle at two points: moving "
    "them places and tilts the needle. Simulated in MuJoCo; block a is the upper block."
)
MARKS_TEXT = (
    "Red dot = needle tip, green = its target. Inset: tip close-up, a 2-D view with the same "
    "scale in every panel and over the whole video (the caption's tip error is the 3-D "
    "distance). Plot: y_a error = reference - block a's y (mm)."
)


def delay_text(setup: CaseSetup) -> str:
    """The command delay the case runs over, as captioned: ``"TD = 250 ms"`` for a constant
    delay, e.g. ``"TD = 250 ± 50 ms, 1 % loss"`` over a link (its own or a scenario's)."""
    link = setup.loop_params().link
    if link is None:
        return f"TD = {setup.case.delay_ms:g} ms"
    up = link.uplink
    text = f"TD = {up.delay_ms:g}"
    if up.drift_to_ms is not None:
        text += f" → {up.drift_to_ms:g}"
    if up.jitter != "none" and up.jitter_ms > 0:
        text += f" ± {up.jitter_ms:g}"
    text += " ms"
    loss = up.loss + up.burst_loss
    if loss > 0:
        text += f", {loss * 100:g} % loss" + (" in bursts" if up.burst_loss > 0 else "")
    return text


def protocol_text(setup: CaseSetup) -> str:
    """How the case runs: its lead-in, whether the controller is told the delay, whether the
    reference is previewed, e.g. ``"no lead-in, delay told"``."""
    lead = setup.loop_params().lead_in_s
    parts = [f"{lead:g} s lead-in at rest" if lead > 0 else "no lead-in"]
    mode = delay_mode(setup.controller)
    parts.append(
        {"known": "delay told", "learned": "delay learned from the link"}.get(
            mode, "no delay model"
        )
    )
    if setup.controller.live_reference:
        parts.append("reference streamed live")
    return ", ".join(parts)


def case_caption(setup: CaseSetup) -> tuple[str, str]:
    """The first two caption lines of a case's panel: label and delay, then its protocol."""
    return f"{setup.case.label}, {delay_text(setup)}", protocol_text(setup)


def title_texts(cfg: ExperimentConfig, setups: Sequence[CaseSetup]) -> list[CardText]:
    """The title card: title, the robot, each case (panel position, controller in words, delay,
    protocol), a warning when the protocols differ, the marks and the plot."""
    from needlebot.render import CardText

    delays = list(dict.fromkeys(delay_text(s) for s in setups))
    title = (
        f"Needle positioning over a command delay, {delays[0]}"
        if len(delays) == 1
        else "Needle positioning over a command delay"
    )
    texts = [CardText(title, "title"), CardText(ROBOT_TEXT)]
    where = _positions(len(setups))
    for pos, s in zip(where, setups, strict=True):
        texts.append(CardText(f"{pos}: {s.case.label}", "heading"))
        texts.append(
            CardText(f"{controller_text(s.controller)}. {delay_text(s)}, {protocol_text(s)}.")
        )
    protocols = {protocol_text(s) for s in setups}
    if len(protocols) > 1:
        texts.append(
            CardText(
                "Not the same protocol: "
                + "; ".join(f"{s.case.label}: {protocol_text(s)}" for s in setups)
                + ". A lead-in holds the reference still before t = 0 (not shown), so a "
                "controller with preview starts with its delay line filled.",
                "heading",
            )
        )
    texts.append(
        CardText(f"{cfg.loop.duration_s:g} s at Ts = {cfg.loop.ts_s * 1e3:g} ms. {MARKS_TEXT}")
    )
    return texts


def _positions(n: int) -> list[str]:
    if n == 1:
        return ["The case"]
    if n == 2:
        return ["Left", "Right"]
    return [f"Panel {i + 1} (from the left)" for i in range(n)]


def _column(key: str) -> str:
    """A column head: ``"TD 250 ms"`` for a constant delay, the scenario's name for a link."""
    try:
        return f"TD {float(key):g} ms"
    except ValueError:
        return key


def end_texts(
    cfg: ExperimentConfig, results: Sequence[CaseResult], shown: Sequence[str]
) -> list[CardText] | None:
    """The end card: the run's Table 1 (y_a error std, cm, mean over the seeds) per controller
    and delay or link, the paper's printed values below, ``*`` on the controllers shown; None
    when the run has no Table 1 (not paper sines, or no complete case)."""
    from needlebot.experiment.paper import PAPER_TABLE1_CM, table1_rows
    from needlebot.render import CardText, table_text

    if cfg.reference.kind != "paper-sines":
        return None
    rows = [r for r in table1_rows(cfg, list(results), None) if r["std_cm"]["mean"] is not None]
    if not rows:
        return None
    cols = list(dict.fromkeys(r["scenario"] or f"{r['delay_ms']:g}" for r in rows))
    by: dict[str, dict[str, str]] = {}
    for r in rows:
        col = r["scenario"] or f"{r['delay_ms']:g}"
        by.setdefault(r["controller"], {})[col] = f"{r['std_cm']['mean']:.4f}"
    lead = {r["controller"]: r["lead_in_s"] for r in rows}
    header = ["controller", "lead-in", "delay model", *(_column(k) for k in cols)]
    table = [
        [
            ("* " if c in shown else "  ") + c,
            f"{lead[c]:g} s",
            delay_model_text(cfg.controller(c)),
            *(v.get(k, "-") for k in cols),
        ]
        for c, v in by.items()
    ]
    for family, name in (("MPC", "paper's MPC"), ("pid", "paper's PID")):
        printed = [PAPER_TABLE1_CM.get(f"Y1-{family}-{k}") for k in cols]
        if any(p is not None for p in printed):
            model = "none"  # neither of the paper's controllers models the delay
            cells = ("-" if p is None else f"{p:.4f}" for p in printed)
            table.append(["  " + name, "0 s", model, *cells])
    seeds = len(cfg.case_seeds)
    return [
        CardText("Table 1 of this run", "title"),
        CardText(
            f"Std of the y_a error (cm), mean over {seeds} seed{'s' if seeds > 1 else ''}; "
            "columns: a constant delay TD or a link; * = shown in this video; delay model: "
            "none, told, or learned from the link starting from its initial guess. The last "
            "rows are the paper's printed values (its runs had no lead-in). Every row with its "
            f"spread: {cfg.name}'s table1.md."
        ),
        CardText(table_text(header, table), "mono"),
    ]
