"""Model cards: README.md with Hugging Face front matter (written by ``huggingface_hub``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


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
    """The card's markdown: Hugging Face front matter written by ``huggingface_hub``'s
    ``ModelCardData`` (``library_name``, ``base_model``, ``datasets`` with their versions,
    model-index metrics, and enquery's lineage under ``enquery:``) and the sections."""
    from huggingface_hub import EvalResult, ModelCardData

    results = [EvalResult(task_type="reinforcement-learning", task_name="social navigation",
                          dataset_type="enquery/SocialNav-v0", dataset_name=card.metrics_dataset,
                          metric_type=k, metric_name=k, metric_value=round(float(v), 4))
               for k, v in card.metrics.items()]
    extra: dict[str, Any] = {"enquery": card.lineage} if card.lineage else {}
    data = ModelCardData(library_name=card.library, license="mit",
                         tags=["enquery", "robot-navigation", "rlhf", *card.tags],
                         base_model=card.base_model or None, datasets=card.datasets or None,
                         model_name=card.title if results else None,
                         eval_results=results or None, **extra)
    lines = ["---", data.to_yaml().strip(), "---", "", f"# {card.title}", "", card.summary, ""]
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
