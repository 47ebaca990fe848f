"""The tuning history figure: the objective's unit on the y axis, the defaults as a line, every
pruned trial shown."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import optuna  # noqa: E402

from needlebot.tuning.history import history_figure, metric_unit  # noqa: E402


def _study() -> optuna.Study:
    study = optuna.create_study(study_name="s")
    dist = {"kp": optuna.distributions.FloatDistribution(0.1, 10.0)}
    for i, v in enumerate([0.5, 0.3, 0.4, 0.2]):
        study.add_trial(
            optuna.trial.create_trial(params={"kp": 1.0 + i}, distributions=dist, value=v)
        )
    for i in range(3):
        study.add_trial(
            optuna.trial.create_trial(
                params={"kp": 5.0 + i},
                distributions=dist,
                state=optuna.trial.TrialState.PRUNED,
                intermediate_values={0: 9.0},
            )
        )
    return study


def test_units_defaults_line_and_pruned_trials():
    assert metric_unit("ya_error_std_cm") == "cm" and metric_unit("overshoot_pct") == "%"
    fig = history_figure(_study(), "mean of ya_error_std_cm over 1 case", "cm", 0.45)
    ax = fig.axes[0]
    assert ax.get_ylabel() == "objective (cm)" and ax.get_xlabel() == "trial number"
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    defaults = [ln for label, ln in lines.items() if label.startswith("the defaults")]
    assert defaults and np.allclose(defaults[0].get_ydata(), 0.45)
    pruned = [ln for label, ln in lines.items() if label.startswith("pruned (3)")]
    assert pruned and list(pruned[0].get_xdata()) == [4, 5, 6]
    best = lines["best so far"].get_ydata()
    assert list(best) == [0.5, 0.3, 0.3, 0.2]
    plt.close(fig)
