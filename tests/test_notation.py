"""The preface's notation tables name only what the code has (moved from a self-check cell of
book/01_preface.md): every ``Config.field``, command-line flag, ``CMAES``/``CMAESParameters`` attribute,
``Agent`` attribute, dotted ``ppocma.`` name and trace field the tables give exists, and every default
the tables glue is a field of ``ppocma.Config``."""

from __future__ import annotations

import argparse
import importlib
import inspect
import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PREFACE = ROOT / "book" / "01_preface.md"


def notation_tables() -> str:
    """The preface's notation section, from its label to the references."""
    text = PREFACE.read_text()
    start, end = text.index("(notation)="), text.index("## References")
    return text[start:end]


def code_names(text: str) -> list[str]:
    """Every inline-code span of the tables' rows."""
    rows = "\n".join(line for line in text.splitlines() if line.startswith("|"))
    rows = re.sub(r"\{glue:text\}`[^`]*`", " ", rows)  # the glued defaults are values, not names
    return re.findall(r"`([^`\n]+)`", rows)


def cli_flags(parser: argparse.ArgumentParser) -> set[str]:
    found = set()
    for action in parser._actions:
        found.update(action.option_strings)
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                found |= cli_flags(sub)
    return found


def test_the_tables_are_found_and_name_things():
    names = code_names(notation_tables())
    assert "Config.iteration_budget" in names and "--N" in names and "CMAES.p_c" in names
    assert "nt_iteration_budget" not in names  # the glued defaults are not code names


def test_every_config_field_and_glued_default_exists():
    from ppocma import Config

    text = notation_tables()
    fields = set(Config.__dataclass_fields__)
    named = {m for n in code_names(text) for m in re.findall(r"^Config\.(\w+)$", n)}
    glued = set(re.findall(r"\{glue:text\}`nt_(\w+)`", text))
    assert len(named) >= 15 and glued
    assert sorted(named - fields) == [] and sorted(glued - fields) == []
    assert glued <= named  # a default is shown only beside the field it is the default of
    cell = PREFACE.read_text().split("# The right-hand column of the first table")[1].split("```")[0]
    assert sorted(glued - set(re.findall(r'"(\w+)"', cell))) == []  # the preface's cell glues each one


def test_every_command_line_flag_exists():
    from ppocma.cli import build_parser

    flags = {n for n in code_names(notation_tables()) if n.startswith("--")}
    assert {"--N", "--K", "--minibatch", "--H", "--eps", "--entropy", "--lr", "--gamma", "--gae-lambda",
            "--action-repeat"} <= flags
    assert sorted(flags - cli_flags(build_parser())) == []


def test_every_cma_es_name_exists():
    from ppocma.es import CMAES, CMAESParameters

    names = code_names(notation_tables())
    cmaes = CMAES(0.0, 1.0, dim=2, seed=0, record=True)
    cmaes.tell(cmaes.ask(), np.zeros(cmaes.popsize))
    attrs = [m for n in names for m in re.findall(r"^CMAES\.(\w+)$", n)]
    params = [m for n in names for m in re.findall(r"^CMAESParameters\.(\w+)$", n)]
    assert {"dim", "popsize", "mean", "sigma", "C", "cov", "p_c", "p_sigma"} <= set(attrs)
    assert {"popsize", "mu", "weights", "mueff", "c_c", "c_1", "c_mu", "c_sigma", "d_sigma"} <= set(params)
    assert [a for a in attrs if not hasattr(cmaes, a)] == []
    assert [a for a in params if a not in CMAESParameters.__dataclass_fields__] == []
    assert "p_c" in cmaes.trace[0]  # "the trace field `p_c`"


def test_every_agent_and_dotted_name_exists():
    from ppocma.agent import Agent
    from ppocma.scaling import ObsScaler

    names = code_names(notation_tables())
    for attr in (m for n in names for m in re.findall(r"^Agent\.(\w+)", n)):
        assert hasattr(Agent, attr) or f"self.{attr}" in inspect.getsource(Agent.__init__), attr
    dotted = [n for n in names if re.fullmatch(r"ppocma(\.\w+)+", n)]
    assert {"ppocma.losses.mirror", "ppocma.es.positive_rank_weights", "ppocma.scaling.ObsScaler"} <= set(dotted)
    for name in dotted:
        module, _, attr = name.rpartition(".")
        assert hasattr(importlib.import_module(module), attr), name
    scaler = ObsScaler(2)
    assert hasattr(scaler, "scale") and hasattr(scaler, "kappa")  # "(`scale`, `kappa`)"


@pytest.mark.parametrize("field", ["obs", "actions", "step_mean", "step_cov", "advantages_raw", "advantages",
                                   "mirrored_actions", "mirrored_weights"])
def test_every_trace_field_the_tables_name_is_documented(field):
    from ppocma.records import __doc__ as records_doc

    assert f"`{field}`" in notation_tables()
    assert f"``{field}``" in records_doc
