"""Model cards: README.md with Hugging Face style YAML front matter."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any


def _yaml_scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    return json.dumps(str(value))  # JSON strings are valid YAML scalars


def _yaml(data: Any, indent: int = 0) -> list[str]:
    pad = "  " * indent
    lines: list[str] = []
    if isinstance(data, dict):
        for key, value in data.items():
            if isinstance(value, dict | list) and value:
                lines.append(f"{pad}{key}:")
                lines.extend(_yaml(value, indent + 1))
            elif isinstance(value, dict | list):
                lines.append(f"{pad}{key}: {'{}' if isinstance(value, dict) else '[]'}")
            else:
                lines.append(f"{pad}{key}: {_yaml_scalar(value)}")
    elif isinstance(data, list):
        for item in data:
            if isinstance(item, dict):
                sub = _yaml(item, indent + 1)
                lines.append(f"{pad}- {sub[0].strip()}")
                lines.extend(sub[1:])
            else:
                lines.append(f"{pad}- {_yaml_scalar(item)}")
    return lines


@dataclass
class ModelCard:
    """What a card says. ``metrics`` become model-index results in the front matter."""

    title: str
    summary: str
    tags: list[str] = field(default_factory=list)
    datasets: list[str] = field(default_factory=list)
    metrics: dict[str, float] = field(default_factory=dict)
    metrics_dataset: str = "enquery evaluation scenes"
    command: str = ""
    hyperparameters: dict[str, Any] = field(default_factory=dict)
    sections: dict[str, str] = field(default_factory=dict)  # heading -> markdown body
    # enquery's folders (config.json + safetensors) are read by enquery, not by SB3's loader
    library: str = "enquery"
    base_model: str | None = None  # the checkpoint this one was made from (lineage)
    lineage: dict[str, Any] = field(default_factory=dict)  # front matter ``enquery:``
    usage: str = ""  # a code block showing how to load and use it


def render_card(card: ModelCard) -> str:
    """The card's markdown: Hugging Face front matter (``huggingface_hub.ModelCard`` reads it:
    ``base_model``, ``datasets`` with their versions, model-index metrics, and enquery's
    lineage) and the sections."""
    front: dict[str, Any] = {
        "library_name": card.library,
        "license": "mit",
        "tags": ["enquery", "robot-navigation", "rlhf", *card.tags],
    }
    if card.base_model:
        front["base_model"] = card.base_model
    if card.datasets:
        front["datasets"] = card.datasets
    if card.lineage:
        front["enquery"] = card.lineage
    if card.metrics:
        front["model-index"] = [{
            "name": card.title,
            "results": [{
                "task": {"type": "reinforcement-learning", "name": "social navigation"},
                "dataset": {"type": "enquery/SocialNav-v0", "name": card.metrics_dataset},
                "metrics": [{"type": k, "name": k, "value": round(float(v), 4)}
                            for k, v in card.metrics.items()],
            }],
        }]
    lines = ["---", *_yaml(front), "---", "", f"# {card.title}", "", card.summary, ""]
    if card.command:
        lines += ["## How it was made", "", "```bash", card.command, "```", ""]
    if card.hyperparameters:
        lines += ["## Hyperparameters", "", "| name | value |", "| --- | --- |"]
        lines += [f"| {k} | `{v}` |" for k, v in card.hyperparameters.items()]
        lines.append("")
    sections = dict(card.sections)
    if card.usage:
        lines += ["## Usage", "", card.usage.strip(), ""]
    if card.metrics:
        lines += ["## Evaluation", "", "| metric | value |", "| --- | --- |"]
        lines += [f"| {k} | {v:.4g} |" for k, v in card.metrics.items()]
        lines.append("")
        if "Evaluation" in sections:  # one Evaluation section: the table, then the prose
            lines += [sections.pop("Evaluation").strip(), ""]
    for heading, body in sections.items():
        lines += [f"## {heading}", "", body.strip(), ""]
    return "\n".join(lines)
