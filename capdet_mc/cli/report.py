"""``capdet-mc report RESULTS_DIR [--out DIR]`` and ``capdet-mc show SOLVE_DIR [--out DIR]``."""

from __future__ import annotations

from pathlib import Path

import typer

from ..config import ConfigError
from .errors import fail, guarded


def register(app: typer.Typer) -> None:
    """Add ``report`` and ``show`` to the capdet-mc command line."""

    @app.command("report")
    @guarded
    def report_cmd(
        results_dir: Path = typer.Argument(..., help="campaign results folder (written by 'capdet-mc run')"),
        out: Path | None = typer.Option(None, "--out", help="output folder (default: RESULTS_DIR/report)"),
    ) -> None:
        """Figures of the paper's Sec. 5 (Figs. 7-10) and more, with the table behind each, from a campaign."""
        from ..report.data import load_campaign
        from ..report.experiment import build_experiment_report, is_experiment
        from ..report.index import build_report

        dest = out if out is not None else Path(results_dir) / "report"
        if is_experiment(results_dir):  # a kind: experiment campaign has its own section (capdet_mc.report.experiment)
            try:
                rep = build_experiment_report(results_dir, dest)
            except ConfigError:
                raise
            except Exception as e:  # noqa: BLE001 - a section that raises is a bug: one line, exit code 1
                fail(f"{results_dir}: the report failed: {type(e).__name__}: {e}".replace("\n", " "), code=1)
            typer.echo(f"{results_dir}: experiment campaign; {len(rep.figures)} figures")
            typer.echo(f"wrote {rep.index_md} and {rep.index_html}")
            return
        camp = load_campaign(results_dir)
        try:
            rep = build_report(camp, dest)
        except Exception as e:  # noqa: BLE001 - a section that raises is a bug: one line, exit code 1
            fail(f"{results_dir}: the report failed: {type(e).__name__}: {e}".replace("\n", " "), code=1)
        state = f"{camp.n_missing} missing" if camp.n_missing else "complete"
        typer.echo(f"{camp.name}: {len(camp.df)} jobs ({state}); {len(rep.figures)} figures")
        typer.echo(f"wrote {rep.index_md} and {rep.index_html}")

    @app.command("show")
    @guarded
    def show_cmd(
        solve_dir: Path = typer.Argument(..., help="folder written by 'capdet-mc solve --out'"),
        out: Path | None = typer.Option(None, "--out", help="output folder (default: SOLVE_DIR/show)"),
        animation: bool = typer.Option(True, "--animation/--no-animation", help="also write the GIF (or MP4) animation"),
        seconds: float = typer.Option(10.0, "--seconds", min=1.0, max=120.0, help="animation length, s"),
    ) -> None:
        """Pictures of one maneuver: 3-D path around the tumbling target, time histories, momenta, animation."""
        from ..report.maneuver import load_solve
        from ..report.show import show

        sol = load_solve(solve_dir)
        dest = out if out is not None else Path(solve_dir) / "show"
        written = show(sol, dest, animation=animation, seconds=seconds)
        for p in written:
            typer.echo(f"wrote {p}")
