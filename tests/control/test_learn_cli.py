import argparse

import pytest

from manta.cli import learn
from manta.control.references import reference_named


def _parse(argv):
    parser = argparse.ArgumentParser()
    learn.register(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def test_learn_command_defaults_to_the_cpu_profile_on_the_training_reference():
    args = _parse(["learn"])
    assert (args.profile, args.reference, args.duration, args.func) == (
        "cpu",
        "training",
        30.0,
        learn.run,
    )


def test_reference_argument_names_a_family_and_seed():
    ref = reference_named("helix:4", 10.0)
    assert ref.name == "helix_4" and ref.duration_s == pytest.approx(10.0)
    assert reference_named("training", 5.0).family == "training"


def test_unknown_reference_family_is_refused_listing_the_families():
    with pytest.raises(ValueError, match="FAMILY:SEED with FAMILY in"):
        reference_named("spiral:1", 10.0)
    with pytest.raises(ValueError, match="FAMILY:SEED"):
        reference_named("helix:x", 10.0)
