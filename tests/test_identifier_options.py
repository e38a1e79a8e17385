"""Identifier options: one frozen dataclass per method, validated with the shared validators."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import idcontrol as ic
from idcontrol.errors import DataError, IncompatibleError, OptionError, UnknownNameError
from idcontrol.models.dmdc import DMDcOptions
from idcontrol.models.edmdc import EDMDcOptions
from idcontrol.models.neural import MLPOptions
from idcontrol.models.residual import ResidualOptions, SparseResidualOptions
from idcontrol.models.sindyc import SINDyCOptions
from idcontrol.models.true import TrueOptions

_TRAJ = ic.collect(ic.make_env("cart"), ic.signals.PRBS(amplitude=10.0), n_steps=120, seed=0)


def test_unknown_option_message_is_exactly_the_documented_one():
    with pytest.raises(OptionError) as info:
        ic.identify("dmdc", _TRAJ, svd_rnk=2)
    assert str(info.value) == ("identify('dmdc') got unknown option(s) 'svd_rnk'; valid options: keep_clipped, "
                               "method, noise_std, svd_output_rank, svd_rank")
    with pytest.raises(OptionError, match=r"identify\('edmdc'\) got unknown option\(s\) 'n_centres'; valid options: "
                                          r"centers, degree, denoise, denoise_passes, keep_clipped, method, n_centers, "
                                          r"noise_std, observables"):
        ic.identify("edmdc", _TRAJ, n_centres=3)
    with pytest.raises(OptionError, match=r"identify\('true'\) got unknown option\(s\) 'saturated'; valid options: "
                                          r"param_scale, plant, plant_params, saturate$"):
        ic.identify("true", _TRAJ, saturated=True)


@pytest.mark.parametrize("cls", [DMDcOptions, EDMDcOptions, SINDyCOptions, TrueOptions, MLPOptions,
                                 ResidualOptions, SparseResidualOptions])
def test_options_are_frozen_dataclasses_with_valid_defaults(cls):
    opts = cls()
    field = dataclasses.fields(cls)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(opts, field, getattr(opts, field))
    assert cls.where.startswith("identify(")


def test_option_values_are_validated_on_construction():
    with pytest.raises(UnknownNameError, match="lstsq"):
        DMDcOptions(method="ls")
    with pytest.raises(DataError, match=r"identify\('dmdc'\): svd_rank: expected an int >= 1, received 0"):
        DMDcOptions(svd_rank=0)
    with pytest.raises(DataError, match=r"keep_clipped: expected True or False, received 1"):
        DMDcOptions(keep_clipped=1)
    with pytest.raises(IncompatibleError, match="noise_std applies to method='tls' only"):
        DMDcOptions(noise_std=[1.0, 1.0])
    with pytest.raises(DataError, match="noise_std: expected positive values"):
        DMDcOptions(method="tls", noise_std=[1.0, 0.0])
    with pytest.raises(DataError, match=r"identify\('edmdc'\): ridge: expected a finite number >= 0, received -1"):
        EDMDcOptions(ridge=-1)
    with pytest.raises(DataError, match=r"n_centers: expected an int >= 1, received True"):
        EDMDcOptions(n_centers=True)
    with pytest.raises(IncompatibleError, match="discrete"):
        SINDyCOptions(discrete=True, substeps=2)
    with pytest.raises(DataError, match=r"identify\('mlp'\): hidden_layer_sizes: expected a tuple of positive ints"):
        MLPOptions(hidden_layer_sizes=(0,))
    assert MLPOptions(hidden_layer_sizes=8).hidden_layer_sizes == (8,)
    with pytest.raises(UnknownNameError, match="mlp, sparse"):
        ResidualOptions(residual="dense")
    with pytest.raises(DataError, match=r"identify\('residual'\): max_iter: expected an int >= 1, received 0"):
        SparseResidualOptions(max_iter=0)
    with pytest.raises(DataError, match="saturate"):
        TrueOptions(saturate="yes")
    # normalised on the way in
    assert EDMDcOptions(ridge=1).ridge == 1.0 and isinstance(EDMDcOptions(ridge=1).ridge, float)
    noise = DMDcOptions(method="tls", noise_std=[1.0, 2.0]).noise_std
    assert isinstance(noise, np.ndarray) and not noise.flags.writeable


def test_the_options_drive_the_fit():
    # the same options, given as keywords, give the model that the dataclass describes
    tls = ic.identify("dmdc", _TRAJ, method="tls")
    assert tls.method == "tls" and tls.info["method"] == "tls"
    with pytest.raises(DataError, match=r"noise_std: expected shape \(2,\), received shape \(3,\)"):
        ic.identify("dmdc", _TRAJ, method="tls", noise_std=[1.0, 1.0, 1.0])


@pytest.mark.parametrize("name", sorted(ic.models.IDENTIFIERS))
def test_the_check_without_data_is_the_one_identify_makes(name):
    """check_identifier_options (what a benchmark grid is checked with before it runs) refuses an unknown option
    with exactly identify's message, and takes what identify takes."""
    from idcontrol.models import check_identifier_options
    with pytest.raises(OptionError) as by_identify:
        ic.identify(name, _TRAJ, svd_rnk=2)
    with pytest.raises(OptionError) as by_check:
        check_identifier_options(name, {"svd_rnk": 2})
    assert str(by_check.value) == str(by_identify.value)
    check_identifier_options(name, {"delays": 2})           # identify's own keywords are every method's


def test_a_method_without_a_declared_check_is_checked_by_its_signature():
    from idcontrol.models import IDENTIFIERS, check_identifier_options
    IDENTIFIERS["toy_ridge"] = ("tests._toys", "fit_toy_ridge", "a test's toy with one option")
    IDENTIFIERS["toy_lstsq"] = ("tests._toys", "fit_toy_lstsq", "a test's toy taking **options")
    try:
        check_identifier_options("toy_ridge", {"alpha": 0.1})
        valid = "alpha, calibrate, delays, ensemble, ensemble_block_length, ensemble_method, ensemble_seed, reconstruct"
        with pytest.raises(OptionError, match=r"identify\('toy_ridge'\) got unknown option\(s\) 'alpah'; valid "
                                              r"options: " + valid):
            check_identifier_options("toy_ridge", {"alpah": 0.1})
        check_identifier_options("toy_lstsq", {"anything": 1})    # **options: it checks them itself, when fitting
    finally:
        del IDENTIFIERS["toy_ridge"], IDENTIFIERS["toy_lstsq"]
