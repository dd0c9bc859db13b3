"""Method labels: what a run is an instance of, built from its config (never parsed back).

``method_label`` names the arm a run belongs to (its algorithm plus the settings that make it a
different arm); runs of one method differ only in their seed, so only they may be averaged.
``method_parts`` splits the label into the columns the API, ``runs.csv`` and compare group by.
"""

from __future__ import annotations

from typing import Any

from worker.config import REEVALUATION_MARKER, RunConfig, ScenarioConfig

# Name markers (inside the "[...]" of a run name) that the report reads back from runs.csv,
# which carries no config column: "k-obs" = observes steps-since-event, "rand<N>" = N extra
# randomised-start evaluation episodes.
OBSERVE_STEPS_MARKER = "k-obs"
STALE_MODEL_MARKER = "stale=model"  # x_bar rolled forward past the horizon
RANDOM_EPISODES_MARKER_PREFIX = "rand"
FEATURES_MARKER = "features"  # observation.kind = features
NORMALIZE_MARKER = "norm"  # observation.normalize
GUARD_MARKER_PREFIX = "guard="  # guard=k4, guard=e0.05, guard=k4+e0.05
REWARD_SCALE_MARKER_PREFIX = "rs="  # reward_scale != 1
TRAIN_NOISE_MARKER = "train-noise"  # randomised training starts (=<stds> unless the eval noise)
SEPARATE_NETWORKS_MARKER = "sep"  # PPO family with separate actor and critic networks
PATH_MARKER_PREFIX = "path="  # scenario.path.kind other than the paper's sine
VEHICLE_MARKER_PREFIX = "vehicle="  # scenario.vehicle other than the paper's
PLANT_MARKER_PREFIX = "plant="  # scenario.plant_mismatch other than the paper's
MEASUREMENT_NOISE_MARKER = "meas-noise"  # noisy measurements of the state
TEACHER_MARKER_PREFIX = "teacher-"  # an imitation learner's teacher: its lookahead's markers


def _base_rule_marker(rule: Any) -> str:
    """A lookahead's base rule (a ``LookaheadHyperparameters``): ``k3``, ``tracking_error=0.0025``,
    ``tracking_error_or_steps=0.01+k4``."""
    if rule.base_rule == "periodic":
        return f"k{rule.base_period_steps}"
    marker = f"{rule.base_variant}={rule.base_threshold:g}"
    return marker + (f"+k{rule.base_max_steps}" if rule.base_max_steps is not None else "")


def _lookahead_markers(rule: Any) -> list[str]:
    """``model=plant`` (a bound) or ``model=nominal``, ``passes=N`` beyond one, ``h=N`` for a
    finite horizon, ``base=<rule>``."""
    markers = [f"model={rule.model}"]
    if rule.passes != 1:
        markers.append(f"passes={rule.passes}")
    if rule.horizon_steps is not None:
        markers.append(f"h={rule.horizon_steps}")
    markers.append(f"base={_base_rule_marker(rule)}")
    return markers


def _policy_markers(algorithm: str, hyper: dict[str, Any]) -> list[str]:
    """The markers of a lookahead's settings or of an imitation learner's teacher."""
    from pydantic import ValidationError

    from worker.config.algorithms import ImitationHyperparameters, LookaheadHyperparameters

    try:
        if algorithm == "lookahead":
            return _lookahead_markers(LookaheadHyperparameters.model_validate(hyper))
        teacher = ImitationHyperparameters.model_validate(hyper).teacher
    except ValidationError:  # a stored config of another version: no markers rather than none
        return []
    if teacher.kind == "base_rule":
        return [TEACHER_MARKER_PREFIX + "rule=" + _base_rule_marker(teacher)]
    return [TEACHER_MARKER_PREFIX + marker for marker in _lookahead_markers(teacher)]


def _scenario_markers(scenario: dict[str, Any]) -> list[str]:
    """The task's departures from the paper's: another path kind, vehicle, plant, noise."""
    markers = []
    path = scenario.get("path") or {}
    if path.get("kind", "sine") != "sine":
        markers.append(PATH_MARKER_PREFIX + str(path["kind"]))
    if scenario.get("vehicle", "paper") != "paper":
        markers.append(VEHICLE_MARKER_PREFIX + str(scenario["vehicle"]))
    if scenario.get("plant_mismatch", "paper") != "paper":
        markers.append(PLANT_MARKER_PREFIX + str(scenario["plant_mismatch"]))
    if scenario.get("measurement_noise_std") is not None:
        markers.append(MEASUREMENT_NOISE_MARKER)
    return markers


def _guard_marker(guard: dict[str, Any]) -> str | None:
    bounds = []
    if guard.get("max_steps_since_event") is not None:
        bounds.append(f"k{int(guard['max_steps_since_event'])}")
    if guard.get("max_tracking_error_m") is not None:
        bounds.append(f"e{float(guard['max_tracking_error_m']):g}")
    return GUARD_MARKER_PREFIX + "+".join(bounds) if bounds else None


def _train_noise_marker(scenario: dict[str, Any]) -> str | None:
    noise = scenario.get("train_initial_state_noise")
    if noise is None:
        return None
    evaluation_noise = scenario.get("initial_state_noise", ScenarioConfig().initial_state_noise)
    if [float(v) for v in noise] == [float(v) for v in evaluation_noise]:
        return TRAIN_NOISE_MARKER
    return TRAIN_NOISE_MARKER + "=" + "/".join(f"{float(v):g}" for v in noise)


def method_label(algorithm: str, config: dict[str, Any] | None) -> str:
    """The method a run is an instance of: its algorithm plus what makes it a different arm.

    ``config`` is a run's config JSON (``RunConfig.model_dump(mode="json")``). Markers: the
    baseline's setting (``periodic[k5]``, ``threshold[tracking_error=0.01]``,
    ``threshold[tracking_error_or_steps=0.01,k4]``, ``random[p=0.5]``), ``k-obs`` when the
    policy observes steps-since-event (``observation.steps_since_event``, or the
    ``scenario.observe_steps_since_event`` of configs stored before it), ``features`` and
    ``norm`` for the features observation and normalised observations, ``stale=model`` when
    x_bar rolls forward past the horizon, ``guard=k4``/``guard=e0.05``/``guard=k4+e0.05`` for
    the guard's bounds, ``train-noise`` for randomised training starts (``train-noise=<stds>``
    when they differ from the evaluation noise), ``rs=<scale>`` for a reward scale other than 1,
    ``sep`` for PPO with separate actor and critic networks,
    ``rand<N>`` when its final evaluation adds N randomised starts,
    ``v<V>t<N>`` with validation and test starts (the summary is then over the test starts),
    a lookahead's ``model=plant|nominal``, ``passes=N``, ``h=N`` and ``base=<rule>`` (an
    imitation learner carries its teacher's, prefixed ``teacher-``, or ``teacher-rule=<rule>``),
    ``path=<kind>``, ``vehicle=<preset>``, ``plant=<preset>`` and ``meas-noise`` when the
    scenario's path, vehicle, plant mismatch or measurements are not the paper's,
    ``greedy``/``sample`` when the action selection is not ``auto``, ``re-eval`` for a
    re-evaluation of stored checkpoints (never averaged with the run it re-evaluates). Runs of one method differ only in seed, so only they may be
    averaged; the planned grids name their runs "<method label> rho_c=<rho_c> seed=<seed>".
    """
    config = config or {}
    hyper = config.get("hyperparameters") or {}
    parts: list[str] = []
    if algorithm == "periodic" and "period_steps" in hyper:
        parts.append(f"k{hyper['period_steps']}")
    elif algorithm == "threshold" and "variant" in hyper and "threshold" in hyper:
        parts.append(f"{hyper['variant']}={float(hyper['threshold']):g}")
        if hyper.get("max_steps") is not None:
            parts.append(f"k{int(hyper['max_steps'])}")
    elif algorithm == "random" and "trigger_probability" in hyper:
        parts.append(f"p={float(hyper['trigger_probability']):g}")
    elif algorithm in ("lookahead", "imitation"):
        parts.extend(_policy_markers(algorithm, hyper))
    scenario = config.get("scenario") or {}
    parts.extend(_scenario_markers(scenario))
    observation = config.get("observation") or {}
    # Stored configs from before ``observation`` keep the flag in the scenario (same label).
    if observation.get("steps_since_event") or scenario.get("observe_steps_since_event"):
        parts.append(OBSERVE_STEPS_MARKER)
    if observation.get("kind", "paper") != "paper":
        parts.append(FEATURES_MARKER)
    if observation.get("normalize"):
        parts.append(NORMALIZE_MARKER)
    if scenario.get("stale_prediction") == "model":
        parts.append(STALE_MODEL_MARKER)
    guard_marker = _guard_marker(config.get("guard") or {})
    if guard_marker:
        parts.append(guard_marker)
    train_noise_marker = _train_noise_marker(scenario)
    if train_noise_marker:
        parts.append(train_noise_marker)
    reward_scale = float(config.get("reward_scale", 1.0))
    if reward_scale != 1.0:
        parts.append(f"{REWARD_SCALE_MARKER_PREFIX}{reward_scale:g}")
    if hyper.get("separate_networks"):
        parts.append(SEPARATE_NETWORKS_MARKER)
    random_episodes = config.get("eval_random_episodes") or 0
    if random_episodes:
        parts.append(f"{RANDOM_EPISODES_MARKER_PREFIX}{random_episodes}")
    evaluation = config.get("evaluation") or {}
    validation, test = evaluation.get("validation_starts", 0), evaluation.get("test_starts", 0)
    if validation or test:
        parts.append(f"v{validation}t{test}")
    if evaluation.get("action_selection", "auto") != "auto":
        parts.append(str(evaluation["action_selection"]))
    if config.get("reevaluation"):
        parts.append(REEVALUATION_MARKER)
    return f"{algorithm}[{','.join(parts)}]" if parts else algorithm


def method_parts(algorithm: str, config: dict[str, Any] | None) -> dict[str, str | None]:
    """``method_label`` and the parts of it that tables group and filter by (API and CSV columns).

    - ``method``: the label itself;
    - ``baseline_setting``: a calibrated baseline's setting (``k5``, ``tracking_error=0.01``,
      ``tracking_error_or_steps=0.01,k4``, ``p=0.5``); None for learners and ``always``;
    - ``method_family``: the label without that setting (``periodic[v20t50]`` for
      ``periodic[k5,v20t50]``, the label itself for everything else): the runs among which a
      baseline's setting is calibrated;
    - ``observation``: ``paper`` (the paper's 12 numbers), ``k-obs`` (plus steps-since-event) or
      ``features``, with ``+norm`` when observations are normalised;
    - ``evaluation_protocol``: ``x0`` when the run has no test starts, else ``v<V>t<T>`` (the
      summary is over the test starts), with ``+rand<N>`` when the final evaluation adds N
      randomised starts.
    """
    config = config or {}
    hyper = config.get("hyperparameters") or {}
    method = method_label(algorithm, config)
    setting_label = method_label(algorithm, {"hyperparameters": hyper})
    # The label is "<algorithm>[<markers>]": what the hyperparameters alone add is the setting.
    setting = setting_label[len(algorithm) + 1 : -1] if setting_label != algorithm else None
    family = method_label(algorithm, {**config, "hyperparameters": {}}) if setting else method
    scenario = config.get("scenario") or {}
    observation_config = config.get("observation") or {}
    if observation_config.get("kind", "paper") != "paper":
        observation = FEATURES_MARKER
    elif observation_config.get("steps_since_event") or scenario.get("observe_steps_since_event"):
        observation = OBSERVE_STEPS_MARKER
    else:
        observation = "paper"
    if observation_config.get("normalize"):
        observation += f"+{NORMALIZE_MARKER}"
    evaluation = config.get("evaluation") or {}
    test, validation = evaluation.get("test_starts", 0), evaluation.get("validation_starts", 0)
    protocol = f"v{validation}t{test}" if test else "x0"
    if config.get("eval_random_episodes"):
        protocol += f"+{RANDOM_EPISODES_MARKER_PREFIX}{config['eval_random_episodes']}"
    return {
        "method": method,
        "baseline_setting": setting,
        "method_family": family,
        "observation": observation,
        "evaluation_protocol": protocol,
    }


def run_name(config: RunConfig) -> str:
    """ "<method label> rho_c=<rho_c> seed=<seed>": the name planned grids give a run."""
    label = method_label(config.algorithm, config.model_dump(mode="json"))
    return f"{label} rho_c={config.rho_c:g} seed={config.seed}"
