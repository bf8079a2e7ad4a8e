"""``capdet-mc solve``: one maneuver, with options overriding the scenario."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from .errors import guarded


def _overrides(rate: float | None, t_f: float | None, seed: int | None, sample: int | None, strategy: str | None,
               maneuver: str | None, terminal_velocity: str | None, backend: str | None,
               nodes: int | None, no_verify: bool) -> dict[str, Any]:
    o: dict[str, Any] = {}
    for key, val in (("target.rate_deg_s", rate), ("maneuver.t_f", t_f), ("maneuver.seed", seed),
                     ("maneuver.sample", sample), ("maneuver.strategy", strategy), ("maneuver.kind", maneuver),
                     ("maneuver.terminal_velocity", terminal_velocity), ("guidance.backend", backend),
                     ("guidance.step1.nodes", nodes), ("guidance.step2.nodes", nodes)):
        if val is not None:
            o[key] = val
    if no_verify:
        o["verify.forward_simulation"] = False
    return o


def register(app: typer.Typer) -> None:


    @app.command("solve")
    @guarded
    def solve_cmd(
        scenario: Path | None = typer.Argument(None, help="scenario YAML (default: the paper's, Table 1)"),
        out: Path = typer.Option(Path("results/solve"), "--out", help="output folder"),
        rate_deg_s: float | None = typer.Option(None, "--rate-deg-s", help="initial tumbling rate, deg/s"),
        t_f: float | None = typer.Option(None, "--t-f", help="maneuver time, s"),
        seed: int | None = typer.Option(None, "--seed", help="root seed of the random target state"),
        sample: int | None = typer.Option(None, "--sample", help="sample index under the seed (campaign sample)"),
        strategy: str | None = typer.Option(None, "--strategy", help="nowait | wait"),
        maneuver: str | None = typer.Option(None, "--maneuver", help="capture_detumble | capture_only"),
        terminal_velocity: str | None = typer.Option(None, "--terminal-velocity", help="paper | exact_linear"),
        backend: str | None = typer.Option(None, "--backend", help="clarabel | osqp | ipopt"),
        nodes: int | None = typer.Option(None, "--nodes", help="N1 = N2 (default 101)"),
        no_verify: bool = typer.Option(False, "--no-verify", help="skip the forward simulation"),
    ) -> None:
        """Solve one capture-and-detumble maneuver and write files from which it can be re-derived."""
        from ..config import load_scenario, with_overrides
        from ..solve import solve_maneuver, write_outputs

        sc = load_scenario(scenario)
        o = _overrides(rate_deg_s, t_f, seed, sample, strategy, maneuver, terminal_velocity, backend, nodes, no_verify)
        if o:
            sc = with_overrides(sc, o, source="command line")
        from ..solve import build_chaser

        build_chaser(sc)  # bad URDF / limits -> ConfigError before any work
        res = solve_maneuver(sc)
        write_outputs(res, out)
        _print_summary(res.summary, out)
        if res.summary["status"] == "error":
            raise typer.Exit(1)


def _print_summary(s: dict[str, Any], out: Path) -> None:
    from rich.console import Console
    from rich.table import Table

    con = Console()
    color = {"feasible": "green", "infeasible": "yellow", "not_converged": "yellow"}.get(s["status"], "red")
    con.print(f"[bold {color}]{s['status']}[/]" + (f" at {s['failed_step']}" if s.get("failed_step") else "")
              + (f": {s['message']}" if s.get("message") else ""))
    tab = Table(show_header=False, box=None)
    tab.add_row("maneuver", f"{s['maneuver']} / {s['strategy']} / {s['terminal_velocity']} / {s['backend']}")
    tab.add_row("rate, t_f", f"{s['rate_deg_s']:g} deg/s, {s['t_f']:g} s (start after {s['t_start'] or 0:.1f} s)")
    cap = s.get("capture") or {}
    if cap:
        tab.add_row("|u_m^f|", f"{cap['u_m_f_norm']:.4f} rad/s")
        tab.add_row("|h_r| -> |h_comb|", f"{cap['h_r_norm']:.3f} -> {cap['h_comb_norm']:.2e} N m s")
        tab.add_row("contact mismatch", f"{cap['contact_linear_mismatch'] * 1e3:.1f} mm/s, "
                    f"{cap['contact_angular_mismatch'] * 180 / 3.141592653589793:.2f} deg/s")
    for k in ("step1", "step2"):
        st = s["steps"].get(k) or {}
        if st.get("status"):
            cost = f"{st['cost']:.4g}" if st.get("cost") is not None else "-"
            tab.add_row(k, f"{st['status']}, {st['iterations']} it, J = {cost}, {st['solve_time']:.2f} s")
    v = s.get("verification")
    if v:
        tab.add_row("sim, open loop", f"EE {v['ee_position_error'] * 1e3:.1f} mm, {v['ee_velocity_error'] * 1e3:.1f} mm/s "
                    f"off the fixture; |h_comb| {v['h_comb_norm_sim']:.3f} N m s")
        cl = v.get("closed_loop")
        if cl:
            tab.add_row("sim, tracking", f"EE {cl['ee_position_error'] * 1e3:.1f} mm, {cl['ee_velocity_error'] * 1e3:.1f} mm/s "
                        f"off the fixture; |h_comb| {cl['h_comb_norm_sim']:.3f} N m s; "
                        f"peak control {cl['peak_control_fraction'] * 100:.0f} % of limits")
    con.print(tab)
    con.print(f"written to {out}/")
