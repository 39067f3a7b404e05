"""The shipped checkpoints' cards, re-rendered from their recorded metadata by today's
renderers (the ones every new checkpoint gets), with today's spelling of the command that made
each one::

    python -m enquery.jobs.shipped_cards          # rewrite cards/*/README.md
    python -m enquery.jobs.shipped_cards --check  # exit 1 if a shipped card is not today's

Sections a person added to a card (notes, an extra figure) are kept as they are. The weights
and configs are never touched, so the lineage hashes (:func:`enquery.hashing.artefact_hash`,
which leaves cards out) stay true.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

from enquery import paths
from enquery.fileio import atomic_write

# Today's spelling of the recorded command of each shipped checkpoint (the options renamed
# since: --steps -> --raw.steps / --ensemble.steps, --kappa -> --gmdr.kappa, ...).
COMMANDS = {
    # SB3's TD3.learn (SB3_REFERENCE), which train-raw's default recipe no longer is
    "pi_raw": ("enquery train-raw --out cards/pi_raw --raw.steps 80000 --raw.seed 0 "
               "--raw.trainer sb3 --raw.precision fp32 --raw.saturation-penalty 0 "
               "--raw.actor-learning-rate None --raw.stop-at-success 0 --raw.threads 1"),
    "enquery_ensemble": ("enquery train-ensemble --out cards/enquery_ensemble --ensemble.steps "
                         "25000 --gmdr.kappa 0.0625 --ensemble.seed 0"),
    "reward_enq_oracle": ("enquery train-reward --preferences enq_labels_oracle@v0002 --out "
                          "cards/reward_enq_oracle --overwrite --reward.inputs human"),
    "pi_aligned_enq15": ("enquery alignment-table --out runs/pi_aligned_unified --workers 2 "
                         "--methods EnQ --queries 15 --runs-per-task 1   # this policy: "
                         "runs/pi_aligned_unified/policies/EnQ-15_r0 (repeat 0, the same draws "
                         "as repeat 0 of the 10-run table)"),
}
KEPT = {"pi_raw": ("Notes",), "enquery_ensemble": ("Grid (paper figure a1)", "Notes"),
        "pi_aligned_enq15": (), "reward_enq_oracle": ("Diagnostics", "Training history")}


def sections(card: str) -> dict[str, str]:
    """A card's ``## `` sections: heading -> body."""
    parts = re.split(r"^## (.+)$", card, flags=re.M)
    return {parts[i].strip(): parts[i + 1].strip() for i in range(1, len(parts) - 1, 2)}


def _kept(folder: Path, name: str) -> dict[str, str]:
    found = sections((folder / "README.md").read_text())
    return {h: found[h] for h in KEPT[name] if h in found}


def render(name: str, folder: Path) -> str:
    """Today's card of the shipped checkpoint ``name`` in ``folder``."""
    config = json.loads((folder / "config.json").read_text())
    if name == "pi_raw":
        from enquery.agents.policy_io import load_policy
        from enquery.jobs.raw_card import raw_policy_card

        loaded = load_policy(folder)
        evaluation = json.loads((folder / "evaluation_seed2026.json").read_text())
        return raw_policy_card(loaded.meta["run"], loaded.env_config, loaded.td3_config,
                               evaluation, COMMANDS[name], _kept(folder, name))
    if name == "enquery_ensemble":
        from enquery.jobs.train_ensemble import ensemble_card

        return ensemble_card(config, config["evaluation"], COMMANDS[name], _kept(folder, name))
    if name == "reward_enq_oracle":
        return _reward_card(folder)
    from enquery.jobs.align import aligned_card

    meta: dict[str, Any] = config["meta"]
    return aligned_card(meta, meta["evaluation"], COMMANDS[name])


def _reward_card(folder: Path) -> str:
    """The reward model's card: trained with the recipe of its day (the critic-shaped net on
    the ``human`` inputs), whose other settings are today's defaults."""
    from enquery.jobs.reward import reward_card
    from enquery.reward.model import RewardModel
    from enquery.reward.train import RewardTrainConfig

    model = RewardModel.load(folder)
    kept = _kept(folder, "reward_enq_oracle")
    diagnosis = kept["Diagnostics"].split("\n\n", 1)[1]  # the renderer writes the lead-in
    return reward_card(model, RewardTrainConfig(inputs="human"), model.meta["trained_on"],
                       model.meta["test_accuracy"], model.meta["train_pairs"], "held-out 20 %",
                       COMMANDS["reward_enq_oracle"], diagnosis, kept["Training history"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only say which card is stale")
    args = parser.parse_args()
    stale = []
    for name in COMMANDS:
        folder = paths.CARDS / name
        text = render(name, folder)
        if (folder / "README.md").read_text() != text:
            stale.append(name)
            if not args.check:
                atomic_write(folder / "README.md", text)
    print(("stale: " if args.check else "rewrote: ") + (", ".join(stale) or "none"))
    sys.exit(1 if args.check and stale else 0)


if __name__ == "__main__":
    main()
