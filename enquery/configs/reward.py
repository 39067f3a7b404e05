"""How a reward model is trained (the trainer: :mod:`enquery.reward.train`), and the names of
its inputs and features."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, ClassVar

from enquery.configuration import added_field
from enquery.errors import InvalidInputError
from enquery.limits import check_limits

# What reaches the net. "features": the navigation features phi(s, a) of
# enquery.reward.features, scored by a linear reward w . phi (the default; its L2 strength is
# chosen by cross-validation on the labels). The others keep the critic's shape and zero what
# they leave out: "state-action" (the paper's), "state" (no action: no speed shortcut), "polar"
# (goal and human distance and bearing), "human" (the human's distance and bearing only).
INPUTS = ("features", "state-action", "state", "polar", "human")


L2_GRID = (0.03, 0.3, 3.0, 30.0)  # on feature differences scaled to unit RMS, per pair


# Column 8, the path's per-step measure: "speed" (v, whose sum is the path length) or "detour"
# (v (1 - cos b_g), whose sum is the path length less the distance made towards the goal).
# Both trajectories of an EnQ pair start together and, when both arrive, end at the same goal,
# so the labels cannot tell the two apart (progress sums alike on both sides); as a per-step
# reward, "speed" charges every metre, so a policy can pay less by driving slowly, while
# "detour" charges only motion that does not head for the goal.
PATH_FEATURES = ("speed", "detour")


# Column 14, the obstacle intrusion max(0, r - clearance): its radius r [m]. The default radius
# is the one recorded checkpoints were trained with.
CLEARANCE_RADIUS = 0.75


def check_feature_options(path: str, clearance_radius: float) -> None:
    """Raise ``ValueError`` naming a bad path feature or clearance radius."""
    if path not in PATH_FEATURES:
        raise ValueError(f"path feature must be one of {PATH_FEATURES}, got {path!r}")
    if not 0.0 < clearance_radius <= 6.0:
        raise ValueError(f"clearance radius must lie in (0, 6] m (the lidar's range), got "
                         f"{clearance_radius!r}")


SINGLE_FEATURES = ("off", "test", "select")  # RewardTrainConfig.single_features


PATH_MODELS = ("off", "speed", "detour")  # RewardTrainConfig.path_model


@dataclass(frozen=True)
class RewardTrainConfig:
    # Defaults: chosen on held-out pairs (see cards/experiments/reward_recipes); the paper's
    # literal recipe is ``with_recipe(RewardTrainConfig(), "paper")``: (s, a) inputs, 10 epochs
    # at learning rate 1e-4 over batches of 16 pairs, the best epoch on a 20 % validation split.
    """How a reward model is trained: the inputs, the recipe's optimiser settings, the ensemble
    size and the evidence test."""
    epochs: int = 10  # with steps = 0
    learning_rate: float = 3e-4
    batch_pairs: int = 16  # pairs per step (all of them when fewer)
    val_fraction: float = 0.0  # held out for the best-epoch / best-step choice (0: none)
    seed: int = 0
    ensemble: int = 1  # > 1: that many nets, each from its own seed (B-Pref/PEBBLE style)
    steps: int = 50  # > 0: this many optimisation steps instead of epochs
    weight_decay: float = 1e-4  # AdamW's decoupled weight decay (0: Adam)
    # See enquery.reward.model.INPUTS. "features": a linear reward over the navigation
    # features (enquery.reward.features), fitted exactly (no steps, epochs or learning rate),
    # its L2 strength chosen from ``l2_grid`` by leave-one-out cross-validation on the labels.
    inputs: str = "features"
    normalise_inputs: bool = True  # standardise observation features (RewardNetConfig)
    l2_grid: tuple[float, ...] = L2_GRID
    # Label permutations for the evidence p-value (enquery.reward.linear); 0 skips the test.
    permutations: int = 200
    # "features" only: models on one feature alone (any but time) in the evidence test
    # ("test": the labels' p-value is the best candidate's, the reward the all-feature fit) or
    # also as the reward ("select"); the permutation test repeats the whole selection, so its
    # p-value stays exact. "test" passed more draws of real preferences and aligned as well or
    # better for every piloted teacher; "select" predicts held-out labels better but aligned
    # worse for some (cards/experiments/preference_panel/pilot_seed1001.md). Records made
    # before the field existed used "off".
    single_features: str = added_field("test", recorded="off")
    # "features" only: the path's per-step measure, column 8 (enquery.reward.features):
    # "speed" or "detour" (motion that does not head for the goal).
    path_feature: str = added_field("speed")
    # "features" only: the radius [m] of the obstacle intrusion max(0, r - clearance), column 14.
    clearance_radius: float = added_field(CLEARANCE_RADIUS)
    # "features" with single_features on: radii [m] of obstacle-intrusion sums that enter the
    # evidence test as one-feature candidates only, never the reward. A preference about the
    # closest approach to anything (a minimum, not a sum) lives in a smaller radius than
    # column 14's; the test's p-value stays exact (each permutation repeats them). 0.5 m let
    # obstacle-clearance's labels through the gate in 10 of 10 held-out draws (5 of 10 without)
    # and won the alignment pilot, 5 teachers met against 4
    # (cards/experiments/preference_panel/pilot_seed1001.md, "Obstacle probes"). Records made
    # before the field existed had none.
    probe_radii: tuple[float, ...] = added_field((0.5,), recorded=())
    # "features" with single_features on: the model on the path's measure alone (column 8) can
    # be the reward even where the other one-feature models only test ("speed": as it is;
    # "detour": shaped by the progress towards the goal, v - v cos b_g, whose sum on arrival
    # differs from the path length by the start's distance to the goal alone, and which a
    # policy cannot pay less of by driving slowly). "off": column 8 as the other singles.
    # See cards/experiments/preference_panel/pilot_seed1001.md, "The path model". Records
    # made before the field existed used "off".
    path_model: str = added_field("detour", recorded="off")

    def __post_init__(self) -> None:
        check_limits(self)
        if self.epochs < 1 or self.batch_pairs < 1 or self.ensemble < 1 or self.steps < 0:
            raise InvalidInputError(f"epochs, batch_pairs and ensemble must be >= 1, steps >= 0: {self}")
        if not 0.0 <= self.val_fraction < 1.0 or self.learning_rate <= 0 or self.weight_decay < 0:
            raise InvalidInputError(f"val_fraction in [0, 1), learning_rate > 0, weight_decay >= 0: {self}")
        if self.inputs not in INPUTS:
            raise InvalidInputError(f"inputs must be one of {INPUTS}, got {self.inputs!r}")
        if self.single_features not in SINGLE_FEATURES:
            raise InvalidInputError(f"single_features must be one of {SINGLE_FEATURES}, got "
                                    f"{self.single_features!r}")
        try:
            check_feature_options(self.path_feature, self.clearance_radius)
        except ValueError as exc:
            raise InvalidInputError(f"path_feature / clearance_radius: {exc}") from exc
        for radius in self.probe_radii:
            try:
                check_feature_options(self.path_feature, radius)
            except ValueError as exc:
                raise InvalidInputError(f"probe_radii: {exc}") from exc
        if self.path_model not in PATH_MODELS:
            raise InvalidInputError(f"path_model must be one of {PATH_MODELS}, got "
                                    f"{self.path_model!r}")
        if not self.l2_grid or min(self.l2_grid) <= 0 or self.permutations < 0:
            raise InvalidInputError(f"l2_grid must hold positive strengths and permutations be "
                                    f">= 0: {self.l2_grid}, {self.permutations}")

    def human(self) -> RewardTrainConfig:
        """The previous default: the critic's net on the human's distance and bearing only
        (chosen on held-out oracle pairs; it cannot represent a preference about anything
        else)."""
        return replace(self, inputs="human", normalise_inputs=True, steps=50,
                       learning_rate=3e-4, weight_decay=1e-4)

    # What a command may set beside the recipe: how it runs, not what it learns.
    SCALE_FIELDS: ClassVar[tuple[str, ...]] = ("seed",)

    RECIPES: ClassVar[dict[str, dict[str, Any]]] = {"paper": {
        "epochs": 10, "learning_rate": 1e-4, "batch_pairs": 16, "val_fraction": 0.2, "steps": 0,
        "weight_decay": 0.0, "inputs": "state-action", "normalise_inputs": False}}
