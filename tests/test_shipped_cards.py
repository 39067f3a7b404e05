"""The shipped checkpoints' cards are today's: rendered by today's renderers, front matter that
``huggingface_hub`` reads (library enquery, base model, pinned datasets), and a "How it was
made" command whose every option the command accepts today."""

import re
import shlex
from pathlib import Path

import pytest
import typer

from enquery import paths
from enquery.cli import load_app
from enquery.jobs.shipped_cards import COMMANDS, render

CARDS = sorted(p for p in Path(paths.CARDS).rglob("README.md")
               if "## How it was made" in p.read_text())


def _commands(card: Path) -> list[str]:
    text = card.read_text().split("## How it was made", 1)[1]
    block = re.search(r"```bash\n(.*?)```", text, flags=re.S)
    assert block, f"{card}: 'How it was made' has no bash block"
    lines = [line.split("  #")[0].split(" # ")[0].strip() for line in block.group(1).splitlines()]
    return [line for line in lines if line.startswith("enquery ")]


def _options(words: list[str]) -> tuple[str, set[str]]:
    # Duck-typed: typer >= 0.29 runs on its own copy of click, whose groups are not click's.
    command = typer.main.get_command(load_app())
    path: list[str] = []
    while hasattr(command, "commands") and words and not words[0].startswith("-"):
        name = words.pop(0)
        assert name in command.commands, f"no command {' '.join([*path, name])}"
        command, path = command.commands[name], [*path, name]
    known = {o for p in command.params for o in getattr(p, "opts", ()) + getattr(p, "secondary_opts", ())}
    return " ".join(path), known


@pytest.mark.parametrize("card", CARDS, ids=lambda p: str(p.relative_to(paths.CARDS).parent))
def test_every_how_it_was_made_command_is_valid_today(card):
    commands = _commands(card)
    assert commands, f"{card}: no enquery command in 'How it was made'"
    for line in commands:
        words = shlex.split(line)[1:]
        name, known = _options(list(words))
        given = [w.split("=")[0] for w in words if w.startswith("--")]
        unknown = [w for w in given if w not in known]
        assert not unknown, f"{card}: `enquery {name}` has no option {unknown}"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_shipped_cards_are_what_todays_renderers_write(name):
    folder = Path(paths.CARDS) / name
    assert (folder / "README.md").read_text() == render(name, folder), (
        f"{folder}/README.md is stale: python -m enquery.jobs.shipped_cards")


def test_huggingface_hub_reads_every_model_card():
    from huggingface_hub import ModelCard

    for name in ("pi_raw", "enquery_ensemble", "pi_aligned_enq15", "reward_enq_oracle"):
        data = ModelCard.load(Path(paths.CARDS) / name / "README.md").data
        assert data.library_name == "enquery", name
        assert all(re.search(r"@v\d{4}$", d) for d in data.datasets or []), (name, data.datasets)
    for name in ("enquery_ensemble", "pi_aligned_enq15"):  # made from pi_raw
        data = ModelCard.load(Path(paths.CARDS) / name / "README.md").data
        assert data.base_model == "cards/pi_raw" and data.datasets, name


def test_each_card_folder_holds_at_most_one_script():
    """A card holds its README, figures, JSON and at most one script (the one that rebuilds its
    tables from its recorded cells); experiments live in ``enquery.experiments``."""
    folders = {p.parent for p in Path(paths.CARDS).rglob("README.md")}
    crowded = {str(f): sorted(s.name for s in f.glob("*.py")) for f in folders
               if len(list(f.glob("*.py"))) > 1}
    assert crowded == {}


def test_the_shipped_pi_raw_command_still_runs_the_recipe_that_made_it():
    """train-raw's default recipe changed after the shipped pi_raw was trained: its command
    names every setting of SB3's reference, so it resolves (no refusal) to what made it."""
    from enquery.configs.jobs import SB3_REFERENCE, TrainRawJob
    from enquery.configuration import apply_overrides

    words = shlex.split(COMMANDS["pi_raw"])[2:]
    flags = dict(zip(words[::2], words[1::2], strict=True))
    overrides = {k[2:].replace("-", "_"): v for k, v in flags.items() if k.startswith("--raw.")}
    raw = apply_overrides(TrainRawJob(), overrides).raw
    inert = {"stop_confirm_episodes"}  # the stop's second look, without a stop
    assert {k: getattr(raw, k) for k in SB3_REFERENCE if k not in inert} == {
        k: v for k, v in SB3_REFERENCE.items() if k not in inert}
    assert raw.stop_at_success == 0
    assert raw.seed == 0 and raw.threads == 1
