"""`qnav tune`'s report draws Optuna's own pictures of the study, and leaves the rest of qnav's figures alone."""

import matplotlib
import optuna
import pytest

from qnav.cli.tune import MIN_TRIALS_FOR_IMPORTANCE, optuna_plots


def study_of(n_trials: int, report: bool = True) -> optuna.Study:
    def objective(trial: optuna.Trial) -> float:
        lr, depth = trial.suggest_float("lr", 1e-4, 1e-2, log=True), trial.suggest_int("depth", 1, 4)
        for step in range(3) if report else ():
            trial.report(lr * depth * step, step)
        return lr * depth

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="maximize", sampler=optuna.samplers.RandomSampler(seed=0))
    study.optimize(objective, n_trials=n_trials)
    return study


def drawing_style() -> dict:
    """matplotlib's settings less the backend (pyplot picks one when first used)."""
    return {k: v for k, v in matplotlib.rcParams.items() if not k.startswith("backend")}


@pytest.mark.parametrize(("trials", "report"), [(3, True), (MIN_TRIALS_FOR_IMPORTANCE, False)])
def test_the_tuning_report_holds_optunas_pictures_for_what_the_trials_can_show(tmp_path, trials, report):
    style = drawing_style()
    written = {path.name for path in optuna_plots(study_of(trials, report), tmp_path)}
    expected = {"study_history.png", "slice.png"}
    expected |= {"intermediate_values.png"} if report else {"param_importances.png"}  # importances from 10 trials
    assert written == expected and {p.name for p in tmp_path.iterdir()} == expected
    assert all((tmp_path / name).stat().st_size > 10_000 for name in expected)  # a drawn picture, not an empty one
    assert drawing_style() == style  # Optuna's ggplot style stays inside its pictures


def test_a_study_without_a_finished_trial_has_no_pictures(tmp_path):
    assert optuna_plots(optuna.create_study(), tmp_path) == [] and not list(tmp_path.iterdir())
