"""The command line: every command has --help; listings are complete."""

import json

import pytest
from typer.testing import CliRunner

from assemblykit.cli import app

runner = CliRunner()


def test_datasets_lists_shipped_archives_in_full():
    res = runner.invoke(app, ["datasets", "--json"])
    assert res.exit_code == 0, res.output
    rows = {(r["name"], r["source"]): r for r in json.loads(res.stdout)}
    assert (
        rows[("GunPoint", "aeon")]["n_train"] == 50 and rows[("GunPoint", "aeon")]["n_test"] == 150
    )
    table = runner.invoke(app, ["datasets"]).stdout
    assert "PickupGestureWiimoteZ_eq" in table  # names are never truncated


@pytest.mark.parametrize(
    "argv",
    [
        [],
        ["bench"],
        ["encode"],
        ["train"],
        ["predict"],
        ["datasets"],
        ["simulate", "btb"],
        ["simulate", "peg"],
        ["ingest", "dynpick"],
        ["assemble", "peg"],
        ["assemble", "btb"],
        ["tune"],
        ["teach", "record"],
        ["teach", "bench"],
        ["teach", "replay"],
    ],
)
def test_every_command_has_help(argv):
    res = runner.invoke(app, [*argv, "--help"])
    assert res.exit_code == 0 and "Usage" in res.output


@pytest.mark.parametrize("argv", [["simulate", "peg"], ["tune"], ["assemble", "peg"]])
def test_ray_extra_survives_rich_markup(argv):
    # rich reads "[ray]" as a style tag and drops it unless it is escaped
    res = runner.invoke(app, [*argv, "--help"], terminal_width=200)
    assert res.exit_code == 0
    assert "assemblykit[ray]" in " ".join(res.output.split())
