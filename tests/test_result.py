"""The result object: settling time as documented, on synthetic runs."""

import numpy as np
import pytest

from apfc.result import Result


def synthetic(F, t=None, F_d=2.0):
    """A Result with only t, F and F_d meaningful."""
    F = np.asarray(F, float)
    t = np.arange(len(F), dtype=float) if t is None else np.asarray(t, float)
    n, z = len(F), np.zeros(len(F))
    return Result(model="m", controller="c", t=t, q=z, qdot=z, x=z, F=F, F_d=np.full(n, F_d),
                  int_F_err=z, tau=z, V=None, switches=np.zeros((n, 0)), switch_names=(),
                  theta_hat=None, theta_star=np.zeros((n, 0)), theta_names=(), theta_ids=())


IN, OUT = 2.01, 2.1  # inside and outside the 2 % band around F_d = 2


@pytest.mark.parametrize("F, want", [
    ([OUT, OUT, OUT, IN] + [IN] * 96, 3.0),                      # enters at t = 3 and stays
    ([OUT] * 3 + [IN] * 3 + [OUT] + [IN] * 93, 7.0),             # leaves at 6: the last entry counts
    ([IN] * 100, 0.0),                                           # never outside
    ([OUT] * 3 + [IN] * 96 + [OUT], None),                       # ends outside
    ([OUT] * 3 + [IN] * 93 + [OUT] + [IN] * 3, None),            # leaves in the final 5 %
    ([OUT] * 3 + [IN] * 90 + [OUT] + [IN] * 6, 94.0),            # leaves just before the final 5 %
])
def test_settling_time_is_the_last_entry_into_the_band(F, want):
    """Settling time: the last entry into |F - F_d| <= 2 % |F_d| with no exit after it;
    None when the run ends outside or leaves the band in its final 5 %."""
    assert synthetic(F).settling_time() == want


def test_summary_reports_F_minus_F_d_with_its_sign():
    """summary() gives the final F - F_d (not F_d - F) and 'not settled' as None."""
    s = synthetic([OUT] * 10).summary()
    assert s["final_F_minus_F_d"] == pytest.approx(0.1) and s["settling_time"] is None
