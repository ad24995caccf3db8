"""S_thresh as a fraction of the GP's prior variance psi^3 (``--s-thresh-relative``)."""

import pytest

from gpgrasp.cli import main
from gpgrasp.experiments.pipeline import Pipeline, s_thresh_absolute, s_thresh_relative
from gpgrasp.shape.gpis import GPIS


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "cylinder.npz"
    assert main(["model", "cylinder", "--out", str(path), "--json"]) == 0
    return path


def test_the_relative_bound_is_a_fraction_of_the_prior_variance(model_path):
    gp = GPIS.load(model_path)
    prior = gp.psi_**3
    assert s_thresh_absolute(gp, 0.001) == pytest.approx(0.001 * prior)
    assert s_thresh_relative(gp, s_thresh_absolute(gp, 0.002)) == pytest.approx(0.002)
    # the paper's 0.03 under psi = D is 0.03 / D^3 of its prior: 1.5^3 x 0.03 under psi = 1.5 D
    D = gp.psi_ / gp.psi_factor
    assert s_thresh_absolute(gp, 0.03 / D**3) == pytest.approx(gp.psi_factor**3 * 0.03)
    with pytest.raises(ValueError, match="s_thresh_relative"):
        s_thresh_absolute(gp, 0.0)
    with pytest.raises(ValueError, match="s_thresh_relative"):
        Pipeline(s_thresh_relative=-1.0)


def test_plan_takes_one_of_the_two_bounds(model_path, tmp_path, capsys):
    out = tmp_path / "grasps.json"
    with pytest.raises(SystemExit) as exc:
        main(
            ["plan", str(model_path), "--s-thresh", "0.03", "--s-thresh-relative", "0.001", "--out", str(out)]
        )
    assert exc.value.code == 2 and not out.exists()
    assert "not allowed with argument" in capsys.readouterr().err
    assert main(["plan", str(model_path), "--s-thresh-relative", "0", "--out", str(out)]) == 2
    assert "--s-thresh-relative" in capsys.readouterr().err and not out.exists()
