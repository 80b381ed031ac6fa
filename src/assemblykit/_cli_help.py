"""Help texts and defaults shared by every command's ``--workers`` and ``--ray-address``.

Kept in a module that imports nothing, so the CLI modules can use them without loading the
scenes (MuJoCo) when ``assemblykit --help`` is run.
"""

__all__ = ["AUTO_WORKERS", "RAY_ADDRESS_HELP", "WORKERS_HELP", "resume_help"]

#: The default of every ``--workers`` option: one process per CPU this process may use.
AUTO_WORKERS = "auto"
#: The help text of every command's ``--workers`` option.
WORKERS_HELP = (
    "Worker processes: 'auto' (one per CPU this process may use) or N >= 1. The results "
    "are identical for any count."
)
#: The help text of every command's ``--ray-address`` option.
RAY_ADDRESS_HELP = (
    "Run on a Ray cluster: 'auto' (the cluster this machine belongs to, started with `ray "
    "start`), HOST:PORT (its head), 'ray://HOST:10001' (Ray Client) or 'local' (a one-machine "
    "Ray started for this command). Needs `pip install 'assemblykit\\[ray]'`."
)


def resume_help(units: str) -> str:
    """The help text of a command's ``--resume RUN_DIR`` option; ``units`` what it keeps
    ("trials", "fits")."""
    return (
        "Resume this interrupted run (same options). Without it the newest unfinished run of "
        f"the same options under --out is resumed; finished {units} are kept."
    )
