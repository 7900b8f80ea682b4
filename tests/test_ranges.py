"""Every numeric config key has a valid range, checked at composition: a value outside it is
one line naming the key, its value and the range, exit status 2, nothing written."""

from __future__ import annotations

import math

import pytest
from omegaconf import DictConfig, OmegaConf
from test_cli import assert_one_line_error

from wmcdt_cli.errors import UserError
from wmcdt_cli.launch import compose_checked, group_options
from wmcdt_cli.ranges import Range, check_ranges, numeric_keys, range_of


def _configs() -> list[tuple[str, list[str]]]:
    """(config name, overrides) that between them hold every numeric key of every option."""
    eval_options = [[]] + [[f"{group}={option}"]
                           for group in ("method", "channel", "world", "selector")
                           for option in group_options(group)]
    return [("eval", o) for o in eval_options] + [
        ("pretrain", []), ("channel_map", []), ("report", [])]


def _audited() -> tuple[list[DictConfig], dict[str, tuple[int, object]]]:
    """The composed configs, and each numeric key with the first config holding it (its index)
    and its value there."""
    configs = [compose_checked(name, overrides)[0] for name, overrides in _configs()]
    found: dict[str, tuple[int, object]] = {}
    for i, cfg in enumerate(configs):
        for key, value in numeric_keys(cfg).items():
            found.setdefault(key, (i, value))
    return configs, found


CONFIGS, AUDITED = _audited()


def _outside(r: Range, below: bool) -> float | None:
    """A value just outside ``r`` on one side (None where that side is unbounded)."""
    bound, open_ = (r.low, r.low_open) if below else (r.high, r.high_open)
    if math.isinf(bound):
        return None
    step = -1 if below else 1
    return bound if open_ else bound + step * (1 if r.integer or bound == int(bound) else 0.5)


def _cases():
    for key, (config, value) in sorted(AUDITED.items()):
        r = range_of(key)
        sides = [s for s in (_outside(r, True), _outside(r, False)) if s is not None]
        for bad in sides or [math.nan]:  # an unbounded key still takes finite numbers only
            # a list is checked entry by entry: spoil its first one
            spoilt = [bad, *value[1:]] if isinstance(value, list) else bad
            yield pytest.param(config, key, spoilt, id=f"{key}={bad}")


def test_every_numeric_key_of_every_config_option_has_a_range():
    assert len(AUDITED) > 150 and len(list(_cases())) > len(AUDITED)
    assert [k for k in AUDITED if range_of(k) is None] == []


def test_every_default_value_lies_in_its_range():
    """A new key whose default falls under a family's pattern (``method.*`` counts) with a
    value outside it would make every run of that config refuse to start."""
    def admitted(key, value):
        return all(range_of(key).admits(v) for v in (value if isinstance(value, list) else [value]))
    assert [(c, k, v) for k, (c, v) in sorted(AUDITED.items()) if not admitted(k, v)] == []


@pytest.mark.parametrize(("config", "key", "bad"), list(_cases()))
def test_a_value_outside_its_range_is_refused(config, key, bad):
    # the check compose_checked runs, on a composed config with the one value changed (one
    # composition per option, not per value: the commands' own tests below compose them)
    cfg = CONFIGS[config].copy()
    OmegaConf.update(cfg, key, bad, force_add=True)
    with pytest.raises(UserError) as error:
        check_ranges(cfg)
    message = str(error.value)
    assert message.startswith(f"{key}=") and str(range_of(key)) in message
    assert "\n" not in message


@pytest.mark.parametrize("override", [
    "gamma=1", "channel=fixed_per channel.per=0", "method=ppo method.target_kl=null",
    "method=wmcdt method.encoder_every=0", "train.eval_episodes=0", "world.response_time_s=0",
    "method=mbpo method.real_ratio=1", "civ.sample_prob=1",
])
def test_values_on_the_edge_of_their_range_are_accepted(override):
    compose_checked("eval", override.split())


@pytest.mark.parametrize(("command", "args", "needles"), [
    ("eval", ["gamma=1.5"], ["gamma=1.5", "(0, 1]"]),
    ("eval", ["method=random", "world.max_slots=0"], ["world.max_slots=0", ">= 1"]),
    ("train", ["method.twin_lr=-0.1"], ["method.twin_lr=-0.1", "> 0"]),
    ("train", ["method=ppo", "method.gae_lambda=1.2"], ["method.gae_lambda", "[0, 1]"]),
    ("pretrain-encoder", ["pretrain.held_out_fraction=1"], ["held_out_fraction", "(0, 1)"]),
    ("channel-map", ["altitudes_m=[10,-5]"], ["altitudes_m", "every entry"]),
    ("civ-corr", ["civ.sample_prob=0"], ["civ.sample_prob=0", "(0, 1]"]),
    ("report", ["convergence_level=inf"], ["convergence_level", "finite"]),
])
def test_each_command_refuses_an_out_of_range_value_in_one_line(runner, runs_root, command,
                                                                  args, needles):
    assert_one_line_error(runner.invoke(_app(), [command, *args]), *needles)
    assert not runs_root.exists()


def _app():
    from wmcdt_cli.cli import app

    return app
