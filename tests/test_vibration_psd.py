"""PSD tools: equivalent tones and nonnegative shaping-filter fits.

References: a tone A cos(w t) has mean square A^2 / 2 (so A = sqrt(2 P));
the PSD of a second-order filter on unit white noise, |G(j w)|^2 (evaluated
by python-control, a different route from the closed form in the code);
Parseval for a Lorentzian-like peak integrated by quadrature.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from covins.errors import InputError
from covins.vibration.psd import check_psd, equivalent_tones, filter_psd, fit_shaping_filters

F = np.linspace(1.0, 600.0, 4000)
TRUE = (filter_psd(F, 0.3, 40.0, 2 * np.pi * 51, 0.02)
        + filter_psd(F, 0.0, 25.0, 2 * np.pi * 102, 0.05))


def test_filter_psd_is_twice_the_squared_gain_of_the_state_space_system():
    sys = control.ss([[0, 1], [-(2 * np.pi * 51) ** 2, -2 * 0.02 * 2 * np.pi * 51]], [[0], [1]],
                     [[40.0, 0.3]], [[0]])
    w = 2 * np.pi * F[::400]
    gain = np.array([abs(complex(control.evalfr(sys, 1j * x))) ** 2 for x in w])
    assert np.allclose(filter_psd(F[::400], 0.3, 40.0, 2 * np.pi * 51, 0.02), 2 * gain,
                       rtol=1e-12)


def test_fit_recovers_filters_that_generated_the_psd():
    fit = fit_shaping_filters(F, TRUE, [51, 102, 153])
    assert fit.rms_log_error < 1e-4
    assert np.allclose(fit.psd(F), TRUE, rtol=1e-3)
    strong = fit.params[np.argsort(-np.hypot(fit.params[:, 0], fit.params[:, 1]))[:2]]
    found = sorted((round(p[2] / 2 / np.pi), p[3]) for p in strong)
    assert found == [(51, pytest.approx(0.02)), (102, pytest.approx(0.05))]
    assert all(isinstance(s, control.StateSpace) for s in fit.systems)


def test_equivalent_tone_carries_the_peak_power():
    """A narrow peak of known power P gives A = sqrt(2 P)."""
    wn, zeta, b = 2 * np.pi * 51, 0.01, 30.0
    f = np.linspace(0.0, 200.0, 200001)
    psd = filter_psd(f, 0.0, b, wn, zeta)
    # the filter's output variance, b^2 / (4 zeta wn^3) (REFERENCES.md damped oscillator)
    power = b * b / (4 * zeta * wn**3)
    A = equivalent_tones(f, psd, [51.0], 49.0)[0]
    assert A == pytest.approx(math.sqrt(2 * power), rel=2e-3)   # tails beyond +/-49 Hz


@pytest.mark.parametrize("frequency, psd, coherence, message", [
    ([1.0, 2.0], [1.0, -1.0], None, "cannot be negative"),
    ([2.0, 1.0], [1.0, 1.0], None, "increasing"),
    ([1.0, 2.0], [1.0, 1.0], [0.5, 1.5], "coherence must lie in [0, 1]"),
])
def test_bad_psds_are_refused(frequency, psd, coherence, message):
    with pytest.raises(InputError, match=message.replace("[", r"\[").replace("]", r"\]")):
        check_psd(frequency, psd, coherence)


def test_a_tone_above_the_fitted_bandwidth_is_refused():
    fit = fit_shaping_filters(F, TRUE, [51, 102])
    with pytest.raises(InputError, match="above the fitted filters' bandwidth"):
        fit.check_tone(918.0)


def test_an_environment_axis_is_fitted_up_to_its_stated_bandwidth():
    """The x table of a PSD environment made from two known filters (to 600 Hz,
    stated bandwidth 400 Hz): the fit below 400 Hz recovers the generating PSD
    (reference: the filters' closed-form PSD), keeps 400 Hz as its bandwidth
    and refuses a tone above it; tones above a stated bandwidth are refused
    when the environment is built."""
    from covins.vibration.environment import PsdEnvironment, ToneEnvironment
    from covins.vibration.psd import fit_environment

    empty = np.zeros(0)
    env = PsdEnvironment("fit", (F, empty, empty), (TRUE, empty, empty), bandwidth=400.0)
    fit = fit_environment(env, 0, [51, 102, 153])
    below = F[F <= 400.0]
    assert fit.bandwidth == 400.0
    assert np.allclose(fit.psd(below), TRUE[F <= 400.0], rtol=1e-3)
    with pytest.raises(InputError, match=r"above the fitted filters' bandwidth \(400 Hz\)"):
        fit.check_tone(459.0)
    tones = ToneEnvironment("t", np.array([51.0, 459.0]), np.ones((3, 2)))
    with pytest.raises(InputError, match="a tone at 459 Hz lies above the stated bandwidth"):
        PsdEnvironment("fit", (F, empty, empty), (TRUE, empty, empty), tones=tones,
                       bandwidth=400.0)
