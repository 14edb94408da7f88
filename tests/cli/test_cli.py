"""The command line as a whole: every option documented, numbers checked, one-line errors, the
shipped generator and the prepared data as defaults."""
from __future__ import annotations

import argparse

import pytest

from modi.cli import build_parser, main
from modi.cli import options as O


def subcommands() -> dict[str, argparse.ArgumentParser]:
    out = {}

    def walk(parser, prefix):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    inner = any(isinstance(a, argparse._SubParsersAction) for a in sub._actions)
                    if inner:
                        walk(sub, prefix + [name])
                    else:
                        out[" ".join(prefix + [name])] = sub

    walk(build_parser(), [])
    return out


SUBS = subcommands()


def options(parser):
    return [a for a in parser._actions if a.option_strings and a.dest != "help"]


def test_every_option_of_every_subcommand_has_help():
    assert len(SUBS) >= 18
    missing = [f"{name} {a.option_strings[0]}" for name, p in SUBS.items() for a in options(p) if not a.help]
    assert not missing


def test_no_option_states_its_default_twice():
    """An option's help as printed says "(default ..." at most once (modi eval --data said it twice,
    the two disagreeing on the order)."""
    twice = [f"{name} {a.option_strings[0]}: {text}" for name, p in SUBS.items() for a in options(p)
             if (text := p._get_formatter()._expand_help(a)).count("(default") > 1]
    assert not twice


def test_no_numeric_option_is_left_unchecked():
    raw = [f"{name} {a.option_strings[0]}" for name, p in SUBS.items() for a in options(p) if a.type in (int, float)]
    assert not raw


def test_train_help_keeps_to_twelve_options_outside_advanced():
    p = SUBS["train"]
    outside = [a for g in p._action_groups if g.title != "advanced" for a in g._group_actions if a.option_strings]
    assert len(outside) <= 12
    assert any(g.title == "advanced" and len(g._group_actions) >= 10 for g in p._action_groups)


def test_the_same_thing_has_the_same_name():
    """The generator is --ckpt wherever a command reads one; nobody spells it --gen any more."""
    assert not [name for name, p in SUBS.items() for a in options(p) if "--gen" in a.option_strings]
    for name in ("generate", "eval", "directions", "eval-clusters", "train-encoder", "eval-encoder", "invert",
                 "complete", "fuse"):
        ckpt = next(a for a in options(SUBS[name]) if "--ckpt" in a.option_strings)
        assert not ckpt.required and "shipped" in ckpt.help, name


def bad_values(action) -> list[str]:
    """Values the action's checked type must refuse."""
    t = action.type
    probe = {"-1": None, "0": None, "nan": None, "abc": None, "1e999": None}
    out = []
    for text in probe:
        try:
            t(text)
        except argparse.ArgumentTypeError:
            out.append(text)
    return out


def checked_numeric_options():
    for name, p in SUBS.items():
        for a in options(p):
            if a.type is not None and a.type.__name__ in ("int", "float", "list"):
                yield name, a


@pytest.mark.parametrize("name,action", list(checked_numeric_options()),
                         ids=lambda v: v if isinstance(v, str) else v.option_strings[0])
def test_each_numeric_option_refuses_bad_values_in_one_line(name, action, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    bad = bad_values(action)
    assert "abc" in bad  # every checked type refuses text
    for value in bad:
        rc = main([*name.split(), action.option_strings[0], value])
        err = capsys.readouterr().err.strip()
        assert rc == 2, (name, value)
        assert len(err.splitlines()) == 1 and action.option_strings[0] in err and "Traceback" not in err, err
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_checked_types():
    assert O.positive_int("3") == 3 and O.count("0") == 0
    assert O.float_in(0.0, 2.0)("2") == 2.0
    assert O.int_list()("1, 20") == (1, 20) and O.int_list()("") == ()
    for bad, t in (("0", O.positive_int), ("2.5", O.count), ("inf", O.positive_float), ("1.5", O.fraction),
                   ("0", O.positive_float), ("1,0", O.int_list())):
        with pytest.raises(argparse.ArgumentTypeError):
            t(bad)


def test_missing_data_says_how_to_make_it(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MODI_DATA", raising=False)
    assert main(["train", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "data/bandai.npz" in err and "modi data prepare" in err
    assert not (tmp_path / "run").exists()


def test_help_of_every_subcommand_renders(capsys):
    for name in SUBS:
        assert main([*name.split(), "--help"]) == 0
        assert "usage:" in capsys.readouterr().out
