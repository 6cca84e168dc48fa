"""``satpose models``: the shipped models, what they are and how well they do."""

from __future__ import annotations

import json
import re

import typer

#: A decimal number standing alone in a card's text (not part of a name or a version).
_NUMBER = re.compile(r"(?<![\w.])-?\d+\.\d+(?:[eE][-+]?\d+)?(?![\w.])")
SIGNIFICANT = 4


def short_numbers(text: str, digits: int = SIGNIFICANT) -> str:
    """``text`` with each decimal number of more than ``digits`` significant digits
    shown with ``digits`` ("0.8974928324213002 / 0.94" -> "0.8975 / 0.94")."""

    def short(m: re.Match) -> str:
        mantissa = m[0].lower().split("e")[0].lstrip("-").replace(".", "").lstrip("0")
        return f"{float(m[0]):.{digits}g}" if len(mantissa) > digits else m[0]

    return _NUMBER.sub(short, str(text))


def _test_time(cfg) -> str:
    """The inference aids of a config in words (docs/model.md)."""
    kp = cfg.model.pose.keypoints
    parts = ["detector inputs also mirrored"] if cfg.model.detector.tta_flips else []
    if "keypoints" in cfg.model.pose.heads:
        if kp.tta_turns > 1:
            parts.append(f"crops in {kp.tta_turns} turns")
        if kp.retry_crop_scales:
            scales = ", ".join(f"{s:g}x" for s in kp.retry_crop_scales)
            what = "a second crop" if len(kp.retry_crop_scales) == 1 else "more crops, in turn,"
            parts.append(f"{what} at {scales} the box where PnP finds no pose")
        if kp.retry_coarse_scales:
            scales = ", ".join(f"{s:g}x" for s in kp.retry_coarse_scales)
            parts.append(f"then at {scales} the coarse pass's box")
        if kp.recrop:
            parts.append("a second crop about the pose's own box")
    return "; ".join(parts) or "none"


def _spacecraft(m) -> str:
    """The object a shipped model is for: its card's ``spacecraft`` entry, else the
    model folder's spacecraft.json (Tango where there is none)."""
    entry = m.card.get("spacecraft")
    if not isinstance(entry, dict):
        from satpose.spacecraft import read_spacecraft

        sc = read_spacecraft(m.path)
        entry = {"name": sc.name, "keypoints": sc.n_keypoints}
    return f"{entry.get('name', '?')} ({entry.get('keypoints', '?')} keypoints)"


def _describe(m) -> list[str]:
    from satpose.config import load_config

    cfg = load_config(m.path / "config.yaml")
    det, pose = cfg.model.detector, cfg.model.pose
    card = m.card
    lines = [
        f"{m.name}: {card.get('summary', '')}".rstrip(": "),
        f"  spacecraft: {_spacecraft(m)}",
        f"  detector: {det.name} ({det.backbone}), input {det.input_size[1]}x{det.input_size[0]}, "
        f"{det.refine_passes} refinement pass(es)",
        f"  pose: {pose.backbone}, heads {'+'.join(pose.heads)}, crop "
        f"{pose.input_size[1]}x{pose.input_size[0]}",
        f"  test-time: {_test_time(cfg)} (--no-tta turns the augmentation off)",
    ]
    if card.get("data"):
        lines.append(f"  trained on: {card['data']}")
    if card.get("command"):
        lines.append(f"  made with: {card['command']}")
    if card.get("commands"):
        lines += ["  commands:", *(f"    {c}" for c in card["commands"])]
    for key in ("training", "detector training"):
        if card.get(key):
            lines.append(f"  {key}: {short_numbers(card[key])}")
    for name, value in card.get("metrics", {}).items():
        lines.append(f"  {name}: {short_numbers(value)}")
    return lines


def command(
    as_json: bool = typer.Option(False, "--json", help="Print the model cards as JSON."),
) -> None:
    """List the shipped models: name, spacecraft, networks, input sizes, training data
    and command, and their measured accuracy (numbers to 4 significant digits; --json
    gives the cards as stored). A model's name works wherever a run folder does, e.g.
    `satpose predict tango-quick IMAGES --camera speed --out OUT`."""
    from satpose.zoo import shipped_models

    models = shipped_models()
    if as_json:
        typer.echo(json.dumps({m.name: m.card for m in models}, indent=2))
        return
    if not models:
        typer.echo("no shipped models in this installation")
        return
    for m in models:
        typer.echo("\n".join(_describe(m)))
