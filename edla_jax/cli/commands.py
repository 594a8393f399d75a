"""The handlers of the ``edla-jax`` commands: validate, run the job, write, draw, report.

Each handler validates its config first (a bad one raises
:class:`~edla_jax.config.ConfigError` before anything runs or is written, and before
JAX is imported: nothing numeric is imported at the top of this module), calls its job
(:mod:`edla_jax.jobs`), writes the files atomically (:class:`~edla_jax.io.ResultWriter`)
and prints a one-paragraph report. The jobs and plots are imported where they are used, so
that a command pays only for what it runs.
"""

from __future__ import annotations

import math
import shutil
import sys
from pathlib import Path

# The config package imports each schema module on first use: a command defines the
# schemas of its own tables (imported in the command below), not every command's.
from ..config import ConfigError, load_config
from ..io import ResultWriter

__all__ = [
    "command_ascent",
    "command_check",
    "command_dispersion",
    "command_figures",
    "command_optimise",
    "command_simulate",
    "command_staging",
    "command_tune",
]


def _limits(config, guidance=None) -> dict:
    """The limits drawn on the figures: ``[constraints]``'s, and the guidance's path
    limits where those give none."""
    table = config.constraints or {}
    keys = ("max_heat_rate_W_m2", "max_load_factor_g", "max_dynamic_pressure_Pa")
    out = {k: float(table[k]) for k in keys if isinstance(table.get(k), (int, float))}
    for key in ("max_heat_rate_W_m2", "max_load_factor_g"):
        value = getattr(guidance, key, None)
        if value is not None:
            out.setdefault(key, float(value))
    return out


def _formats(args) -> tuple[str, ...]:
    """The table formats asked for with ``--format`` (CSV is always written)."""
    return tuple(getattr(args, "formats", None) or ())


def _figures_collected(writer):
    """The block of a command's figures (:func:`edla_jax.plots.helper.figures_drawn`): it
    yields their :class:`~edla_jax.plots.helper.FigureCalls`, which a console run's
    helper process draws where the command hands them to it; on leaving it every figure
    is on disk (drawn by the helper, by a server's figure workers, or in process), so a
    writer's folder is complete when the writer commits it."""
    from ..plots.helper import figures_drawn  # the plots layer; matplotlib only where figures are drawn

    return figures_drawn(writer)


def _fork_figure_helper() -> None:
    """Fork the figure helper of a console run that draws figures (the command line
    allows it, :mod:`edla_jax.plots.helper`) once the config has been read, before JAX is
    imported: its import of matplotlib then overlaps the command's of JAX and its job. The
    commands whose figures' modules import no JAX fork it: simulate, dispersion, the
    nominal optimisation, staging and ascent."""
    from ..plots import helper

    helper.start()


def _write_trajectory(out: ResultWriter, arrays, summary, config_path, target=None, formats=()) -> None:
    """``trajectory.npz`` and the same flight as a tidy ``trajectory.csv`` (and
    ``trajectory.parquet`` / ``trajectory.nc`` where ``formats`` asks) and as
    ``ground_track.geojson`` / ``ground_track.kml`` for map tools."""
    from ..io import track_geojson, track_kml, trajectory_table

    out.write_npz("trajectory.npz", arrays)
    header, rows = trajectory_table(arrays)
    planet = summary.get("config", {}).get("planet", {}).get("preset")
    properties = {"config": str(config_path), "planet": planet, "status": summary.get("status"),
                  "t_final_s": summary.get("t_final_s")}
    metadata = {"title": "edla-jax trajectory", "Conventions": "CF-1.8",
                **{k: str(v) for k, v in properties.items() if v is not None}}
    out.write_table("trajectory", dict(zip(header, rows.T)), formats, metadata, dim="point")
    out.write_json("ground_track.geojson", track_geojson(arrays, properties, target), compact=True)
    out.write_text("ground_track.kml", track_kml(arrays, name=str(config_path), target=target))


def _status_text(name: str) -> str:
    from ..simulation import TrajectoryStatus

    try:
        return TrajectoryStatus[name].message
    except KeyError:
        return name


def _one_optimisation_kind(config) -> None:
    if config.batch is not None and config.robust is not None:
        raise ConfigError(config.source, "batch", "either a [batch] or a [robust] table, not both")


def _check_robust(config):
    """The ``[robust]`` spec of ``config``, its options and (when it starts from the
    nominal optimum) the nominal tables validated; raises :class:`ConfigError`."""
    from ..config import read_optimise_tables, read_robust_spec, robust_options

    spec = read_robust_spec(config)
    robust_options(config, spec)
    if spec.nominal_first:
        read_optimise_tables(config)
    return spec


def _entry_checks(config) -> list[str]:
    """Validate every table of an entry config for the commands that read it (nothing
    runs); the commands it is valid for."""
    from ..config import (build_phased_problem, build_problem, parse_batch, parse_dispersion, parse_guidance,
                          parse_phases, parse_tuning, read_dispersion_spec, read_guidance, read_optimise_tables)

    # First the tables' own checks, which need no model built (and no JAX) ...
    if config.phases or config.parachutes:
        parse_phases(config)
    if config.guidance is not None:
        read_guidance(config)
    _one_optimisation_kind(config)
    if config.batch is not None:
        parse_batch(config)
    elif config.robust is None and config.objective is not None:
        read_optimise_tables(config)
    if config.dispersion is not None:
        read_dispersion_spec(config)
    # ... then every check, the models' own included (table shapes, finite values).
    build_problem(config)
    commands = ["simulate"]
    if config.phases or config.parachutes:
        build_phased_problem(config)
        commands[0] = "simulate (to the ground)"
    if config.guidance is not None:
        parse_guidance(config)
    _one_optimisation_kind(config)
    if config.batch is not None:
        parse_batch(config)
        commands.append("optimise (batch)")
    elif config.robust is not None:
        _check_robust(config)
        commands.append("optimise (robust)")
    elif config.objective is not None:
        read_optimise_tables(config)
        commands.append("optimise")
    if config.dispersion is not None:
        parse_dispersion(config)
        commands.append("dispersion")
    if config.tuning is not None:
        parse_tuning(config)
        commands.append("tune")
    return commands


def command_check(args) -> int:
    """``edla-jax check CONFIG``: validate the config for every command that reads it,
    running and writing nothing; exit 0 and one line naming those commands, or exit 2
    and the one-line error."""
    from ..config import build_ascent_problem, parse_ascent_config, parse_config, read_toml, require_staging

    data = read_toml(args.config)  # read once: its tables say which schema it is written to
    if "stages" in data or "launch" in data or "staging" in data:
        config = parse_ascent_config(data, source=str(args.config))
        commands = []
        if config.ascent is not None:
            build_ascent_problem(config)
            commands.append("ascent")
        if config.staging is not None:
            require_staging(config)
            commands.append("staging")
    else:
        commands = _entry_checks(parse_config(data, source=str(args.config)))
    print(f"{args.config}: valid for {', '.join(commands) if commands else 'no command'}")
    return 0


def command_simulate(args) -> int:
    """``edla-jax simulate CONFIG``: ``trajectory.npz``, ``summary.json`` and the figures;
    with ``[guidance]``, the closed-loop flight and ``guidance_history.csv`` too."""
    from ..config import build_phased_problem, parse_guidance

    config = load_config(args.config)
    _fork_figure_helper()
    guidance = parse_guidance(config) if config.guidance is not None else None  # bad input ends here
    if config.phases or config.parachutes:
        build_phased_problem(config)
    from ..jobs import run_simulate

    result = run_simulate(config)
    s = result.summary
    target = None
    if guidance is not None:
        target = (s["guidance"]["target"]["latitude_deg"], s["guidance"]["target"]["longitude_deg"])
    with ResultWriter(args.out) as out, _figures_collected(out) as figures:
        if not args.no_plots:  # handed to the helper first: it draws while the files are written
            figures.draw("plot_trajectory", result.arrays, figures.paths, limits=_limits(config, guidance),
                         target=target, config=s.get("config"), guided=guidance is not None)
            if result.history is not None:
                figures.draw("plot_bank_command", result.history, figures.paths("bank_command.png"), summary=s)
            if "landing" in s:
                figures.draw("plot_descent", result.arrays, s, figures.paths("descent.png"))
        _write_trajectory(out, result.arrays, result.summary, args.config, target, _formats(args))
        out.write_json("summary.json", result.summary)
        if result.history is not None:
            names = list(result.history)
            out.write_csv("guidance_history.csv", names, zip(*(result.history[n] for n in names)))
    print(
        f"{args.config}: {_status_text(s['status'])} at t = {s['t_final_s']:.2f} s; "
        f"peak load {s['peak_load_factor_g']:.3f} g, peak heat rate {s['peak_heat_rate_W_m2'] / 1e3:.1f} kW/m^2, "
        f"heat load {s['heat_load_J_m2'] / 1e6:.2f} MJ/m^2, peak dynamic pressure {s['peak_dynamic_pressure_Pa'] / 1e3:.2f} kPa"
    )
    if "landing" in s:
        land = s["landing"]
        opened = ", ".join(f"{c['name']} at Mach {c['open_mach']:.2f} / {c['open_dynamic_pressure_Pa']:.0f} Pa"
                           + (" OUTSIDE ITS WINDOW" if c["window_violated"] else "")
                           for c in s["parachutes"] if c["open_s"] is not None)
        print(f"{args.config}: landed in phase '{land['phase']}' at lat {land['latitude_deg']:.4f} deg, "
              f"lon {land['longitude_deg']:.4f} deg, {land['speed_mps']:.2f} m/s "
              f"(sink {-land['vertical_speed_mps']:.2f} m/s), {land['downrange_m'] / 1e3:.1f} km downrange"
              + (f"; parachutes: {opened}" if opened else ""))
    if guidance is not None:
        g = s["guidance"]
        print(f"{args.config}: guided ({g['law']}): miss {g['miss_m'] / 1e3:.3f} km (downrange "
              f"{g['miss_downrange_m'] / 1e3:+.3f}, crossrange {g['miss_crossrange_m'] / 1e3:+.3f} km), "
              f"{g['reversals']} reversals, mean |bank| {g['mean_abs_bank_deg']:.1f} deg")
    print(f"results in {Path(args.out).resolve()}")
    return 0


def command_optimise(args) -> int:
    """``edla-jax optimise CONFIG``: the nominal optimisation, or the batched one (a
    ``[batch]`` table) or the robust one (a ``[robust]`` table)."""
    from ..config import read_optimise_tables

    config = load_config(args.config)
    _one_optimisation_kind(config)
    if config.batch is not None:
        return _optimise_batch(args, config)
    if config.robust is not None:
        return _optimise_robust(args, config)
    _fork_figure_helper()
    read_optimise_tables(config)  # bad tables: ConfigError before anything runs or is written
    from ..jobs import CHECKPOINT, run_optimise

    out = Path(args.out)
    result = run_optimise(config, iterations=args.iterations, checkpoint=out / CHECKPOINT, resume=args.resume,
                          progress=True)
    with ResultWriter(out) as w, _figures_collected(w) as figures:
        if not args.no_plots:  # handed to the helper first: it draws while the files are written
            from ..plots.optimise_data import figure_data  # the limit mesh, with JAX; no matplotlib

            figures.draw("plot_optimisation", figure_data(result), figures.paths)
        _write_trajectory(w, result.arrays, result.summary, args.config, formats=_formats(args))
        w.write_json("summary.json", result.summary)
        w.write_npz("controls.npz", result.controls)
        w.write_csv("history.csv", result.history_header, result.history)
    o = result.summary["optimisation"]
    if result.message:
        print(f"{args.config}: {result.message}", file=sys.stderr)
    print(
        f"{args.config}: {o['status']} after {o['iterations']} iterations; objective {o['objective']:.8g}, "
        f"final latitude {o['final_latitude_deg']:.4f} deg, t_f {o['t_final_s']:.2f} s, "
        f"worst scaled violation {o['worst_violation']:.2e}"
    )
    print(f"results in {out.resolve()}")
    return 0 if o["status"] in ("converged", "max_iterations") else 1


def _optimise_batch(args, config) -> int:
    """``edla-jax optimise`` for a config with ``[batch]``: ``summary.json``, ``members.csv``,
    ``controls.npz``, ``history.csv`` and the figures."""
    from ..config import parse_batch

    parse_batch(config)  # bad tables: ConfigError before anything runs or is written
    import numpy as np

    from ..jobs import CHECKPOINT, run_optimise_batch
    if not args.no_plots:  # matplotlib's import, only where figures are drawn
        from ..plots import plot_batch

    out = Path(args.out)
    result = run_optimise_batch(config, iterations=args.iterations, checkpoint=out / CHECKPOINT, resume=args.resume,
                                progress=True)
    with ResultWriter(out) as w, _figures_collected(w):
        w.write_json("summary.json", result.summary)
        w.write_csv("members.csv", result.members_header, result.members_rows)
        w.write_npz("controls.npz", result.controls)
        w.write_csv("history.csv", result.history_header, result.history)
        if not args.no_plots:
            plot_batch(result, w.path)
    b = result.summary["batch"]
    c = b["status_counts"]
    lat = result.per_member["final_latitude_deg"]
    print(
        f"{args.config}: {b['members']} members: {c['converged']} converged, {c['max_iterations']} at max_iterations, "
        f"{c['non_finite']} non-finite; final latitude {np.min(lat):.4f}..{np.max(lat):.4f} deg; "
        f"per member {b['per_member_wall_time_s']:.3g} s vs {b['single_wall_time_s']:.3g} s alone "
        f"({b['speedup']:.2f}x)"
    )
    print(f"results in {out.resolve()}")
    return 0 if c["non_finite"] == 0 else 1


def _optimise_robust(args, config) -> int:
    """``edla-jax optimise`` for a config with ``[robust]``: ``summary.json``,
    ``controls.npz`` (both schedules), ``history.csv`` (the robust SQP),
    ``validation_samples.npz`` and the figures."""
    _check_robust(config)  # bad input: ConfigError (exit 2) before anything runs
    from ..jobs import run_robust
    if not args.no_plots:  # matplotlib's import, only where figures are drawn
        from ..plots import plot_robust

    out = Path(args.out)
    result = run_robust(config, iterations=args.iterations, out_dir=out, resume=args.resume, progress=True)
    with ResultWriter(out) as w, _figures_collected(w):
        w.write_json("summary.json", result.summary)
        w.write_npz("controls.npz", result.controls)
        w.write_csv("history.csv", result.history_header, result.history)
        w.write_npz("validation_samples.npz", result.validation, compressed=True)
        if not args.no_plots:
            plot_robust(result, w.path)
    o, v = result.summary["optimisation"], result.summary["validation"]
    if result.message:
        print(f"{args.config}: {result.message}", file=sys.stderr)
    name = result.summary["robust"]["objective"]
    print(f"{args.config}: robust {o['status']} after {o['iterations']} iterations; {name} on {v['samples']} fresh "
          f"samples: nominal schedule {v['nominal']['objective']:.6g}, robust schedule {v['robust']['objective']:.6g}; "
          f"worst scaled violation {o['worst_violation']:.2e}")
    print(f"results in {out.resolve()}")
    return 0 if o["status"] in ("converged", "max_iterations") else 1


def command_dispersion(args) -> int:
    """``edla-jax dispersion CONFIG [--out DIR] [--samples N] [--batch-size B] [--resume]
    [--no-plots] [--format F,...]``: ``samples.npz``, ``samples.csv`` (and ``samples.parquet``,
    ``samples.nc`` where asked), ``summary.json``, ``footprint.geojson`` and
    ``footprint.kml`` (the landings and the footprint ellipse, for map tools) and the figures."""
    from ..config import parse_dispersion, parse_guidance

    config = load_config(args.config)
    _fork_figure_helper()
    parsed = parse_dispersion(config)  # bad input ends here, before anything is written
    target = None
    if config.guidance is not None:
        t = parse_guidance(config).target
        target = (t.latitude_deg, t.longitude_deg)
    import numpy as np

    from concurrent.futures import ThreadPoolExecutor

    from ..io import footprint_geojson, footprint_kml, table_csv
    from ..jobs import run_dispersion, sample_table
    from ..dispersion.distributed import wait_for_all
    if args.out is None:  # a process other than 0 of a multi-process run: it flies its share, writes nothing
        run_dispersion(config, samples=args.samples, batch_size=args.batch_size, resume=args.resume, parsed=parsed)
        wait_for_all()  # until process 0 has written the results
        return 0
    out = Path(args.out)
    checkpoints = out / "checkpoints"
    result = run_dispersion(config, samples=args.samples, batch_size=args.batch_size, checkpoint_dir=checkpoints,
                            resume=args.resume, progress=True, parsed=parsed)
    outline, centre = result.footprint_outline_deg()
    ok = np.asarray(result.samples["success"], dtype=bool)
    landings = (result.samples["landing_lon_deg"][ok], result.samples["landing_lat_deg"][ok])
    ellipse = {k: result.summary["footprint"].get(k) for k in ("n_sigma", "semi_major_m", "semi_minor_m",
                                                                "orientation_deg", "inside_fraction")}
    table = sample_table(result.samples, result.summary)
    # pyarrow formats the samples' CSV text (the longest write) without Python's lock, so
    # it is made on a thread of its own while the other files are written.
    with ThreadPoolExecutor(1, thread_name_prefix="edla-csv") as pool, ResultWriter(out) as w, \
            _figures_collected(w) as figures:
        csv_text = pool.submit(table_csv, table.columns)
        if not args.no_plots:  # handed to the helper first: it draws while the files are written
            nominal = _nominal_landing(config, parsed) if target is None else None
            figures.draw("plot_dispersion", result.samples, result.summary, figures.paths, target=target,
                         nominal=nominal, ellipse_outline_deg=outline)
            if "guidance" in result.summary:
                figures.draw("plot_guided_dispersion", result.samples, result.summary, result.histories,
                             figures.paths)
        # Not compressed: the samples are floats of full entropy, which deflate shrinks by
        # an eighth at forty times the cost of the write (seconds for 10^5 samples).
        w.write_npz("samples.npz", table.npz_arrays())
        w.write_json("summary.json", result.summary)
        w.write_json("footprint.geojson", footprint_geojson(*landings, outline, centre, ellipse, target), compact=True)
        w.write_text("footprint.kml", footprint_kml(*landings, outline, centre, name=str(args.config), target=target))
        w.write_table("samples", table.columns, _formats(args), table.attrs, dataset=table.dataset(),
                      csv_text=csv_text.result())
        if result.histories:
            w.write_npz("guidance_histories.npz", result.histories)
    shutil.rmtree(checkpoints, ignore_errors=True)
    wait_for_all()  # several processes: the others wait for the files
    s = result.summary
    stats = s["statistics"]

    def p(name, q="99.87"):
        v = stats[name]["percentiles"].get(q)
        return math.nan if v is None else v

    fails = ", ".join(f"{k} {v}" for k, v in s["failures"].items() if v) or "none"
    ell = s["footprint"]
    axes = (
        f"{ell['semi_major_m'] / 1e3:.2f} x {ell['semi_minor_m'] / 1e3:.2f} km" if ell.get("semi_major_m") is not None else "n/a"
    )
    print(
        f"{args.config}: {s['samples']} samples in {s['wall_time_s']:.1f} s ({s['samples_per_second']:.0f}/s on "
        f"{s['devices']} {s['platform']} device(s)); failures: {fails}; 99.87 %: peak heat rate "
        f"{p('peak_heat_rate_W_m2') / 1e3:.1f} kW/m^2, peak load {p('peak_load_factor_g'):.2f} g, heat load "
        f"{p('heat_load_J_m2') / 1e6:.2f} MJ/m^2; 3-sigma footprint {axes}"
    )
    g = s.get("guidance")
    if g is not None:
        m = g["miss_m"]
        if m["count"]:
            q = m["percentiles"]
            line = (f"miss median {q['50'] / 1e3:.3f} km, 95 % {q['95'] / 1e3:.3f} km, 99 % {q['99'] / 1e3:.3f} km, "
                    f"max {m['max'] / 1e3:.3f} km; reversals {g['reversals']['mean']:.1f} mean, {g['reversals']['max']:.0f} max")
        else:
            line = "no successful sample"
        ex = g.get("load_factor_exceedance")
        if ex is not None:
            line += f"; P(peak load > {ex['limit']:g} g) = {ex['probability']:.3g}"
        print(f"{args.config}: guided ({g['law']}): {line}")
    print(f"results in {out.resolve()}")
    return 0


def _nominal_landing(config, parsed) -> tuple[float, float] | None:
    """:func:`edla_jax.jobs.nominal_landing_deg`, to mark on the footprint; None (and a
    note) where the nominal cannot be flown."""
    from ..jobs import nominal_landing_deg

    try:
        return nominal_landing_deg(config, parsed)
    except Exception as exc:  # a figure's marker is not worth failing the command for
        print(f"{config.source}: nominal landing not marked on the footprint ({exc})", file=sys.stderr)
        return None


def command_tune(args) -> int:
    """``edla-jax tune CONFIG [--out DIR] [--iterations N] [--train-samples N]
    [--validate-samples N] [--no-plots]``: ``summary.json``, ``history.csv``,
    ``tuned_guidance.toml``, ``validation_samples.npz`` and the figures."""
    from ..config import parse_tuning

    config = load_config(args.config)
    overrides = dict(iterations=args.iterations, train_samples=args.train_samples,
                     validate_samples=args.validate_samples)
    parse_tuning(config, **overrides)  # bad input: ConfigError (exit 2) before anything runs
    from ..io import toml_text
    from ..jobs import run_guidance_tuning
    if not args.no_plots:  # matplotlib's import, only where figures are drawn
        from ..plots import plot_tuning

    out = Path(args.out)
    result = run_guidance_tuning(config, progress=True, **overrides)
    s = result.summary
    comment = (f"The [guidance] table of {args.config} tuned by edla-jax tune ({s['optimisation']['status']} after "
               f"{s['optimisation']['iterations']} iterations):\n"
               + "\n".join(f"  {p['guidance_key']}: {p['config_before']:.6g} -> {p['config_after']:.6g} {p['config_unit']}"
                           for p in s["parameters"].values())
               + "\nPaste it over the config's [guidance] table.")
    with ResultWriter(out) as w, _figures_collected(w):
        w.write_json("summary.json", s)
        w.write_csv("history.csv", result.history_header, result.history)
        w.write_text("tuned_guidance.toml", toml_text("guidance", result.guidance_table, comment))
        if result.arrays:
            w.write_npz("validation_samples.npz", result.arrays, compressed=True)
        if not args.no_plots:
            plot_tuning(result, w.path)
    o, t = s["optimisation"], s["training"]
    if o["message"]:
        print(f"{args.config}: {o['message']}", file=sys.stderr)
    changes = ", ".join(f"{n} {p['config_before']:.4g} -> {p['config_after']:.4g} {p['config_unit']}"
                        for n, p in s["parameters"].items())
    line = (f"{args.config}: tuning {o['status']} after {o['iterations']} iterations on {s['tuning']['train_samples']} "
            f"samples ({s['wall_time_s']:.0f} s): {changes}; training q{s['tuning']['percentile']:g} miss "
            f"{t['objective_before_m']:.0f} -> {t['objective_after_m']:.0f} m")
    v = s["validation"]
    if v is not None:
        def stats(name):
            x = v[name]
            if x["miss_p99_m"] is None:
                return f"{name}: no successful sample"
            text = (f"{name} median {x['miss_median_m'] / 1e3:.3f} km, p99 {x['miss_p99_m'] / 1e3:.3f} km, "
                    f"max {x['miss_max_m'] / 1e3:.3f} km")
            if x["load_factor_exceedance"] is not None:
                text += f", P(g > {x['load_factor_exceedance']['limit']:g}) {x['load_factor_exceedance']['probability']:.3g}"
            return text + f", {x['failed']} failed"
        line += f"; on {v['samples']} fresh samples: {stats('default')}; {stats('tuned')}"
    print(line)
    print(f"results in {out.resolve()}")
    return 0 if o["status"] in ("converged", "max_iterations") else 1


def command_staging(args) -> int:
    """``edla-jax staging CONFIG``: ``summary.json`` (and the figures)."""
    from ..config import load_ascent_config, require_staging

    config = load_ascent_config(args.config)
    require_staging(config)
    _fork_figure_helper()
    from ..jobs import run_staging

    result = run_staging(config)
    with ResultWriter(args.out) as out, _figures_collected(out) as figures:
        if not args.no_plots:  # handed to the helper first: it draws while the summary is written
            from ..plots.ascent_data import staging_curves  # the theory's curves, with JAX; no matplotlib

            figures.draw("plot_staging", result.summary, figures.paths, curves=staging_curves(result.summary))
        out.write_json("summary.json", result.summary)
    s = result.summary
    d, ref = s["design"], s["lagrange"]
    line = ", ".join(f"{m:.4f}" for m in d["mass_ratios"])
    masses = f" ({d['liftoff_mass_kg'] / 1e3:,.1f} t at lift-off)" if "liftoff_mass_kg" in d else ""
    print(f"{args.config}: design ({d['method']}): mass ratios [{line}], lift-off/payload {d['total_to_payload']:.3f}"
          f"{masses}{'' if d['feasible'] else ' - ' + d['label']}")
    if d["method"] != "lagrange":
        state = "feasible" if ref["feasible"] else ref["label"]
        print(f"  reference, the unconstrained Lagrange optimum: lift-off/payload {ref['total_to_payload']:.3f} ({state})")
    print(f"results in {Path(args.out).resolve()}")
    return 0


def command_ascent(args) -> int:
    """``edla-jax ascent CONFIG [--format F,...]``: ``trajectory.npz``, ``trajectory.csv``
    (and ``trajectory.parquet``, ``trajectory.nc`` where asked), ``summary.json`` and the
    figures."""
    from ..config import build_ascent_problem, load_ascent_config

    config = load_ascent_config(args.config)
    _fork_figure_helper()
    build_ascent_problem(config)  # every check of the config before any work or file
    from ..jobs import run_ascent
    from ..jobs.ascent import ascent_table

    result = run_ascent(config)
    with ResultWriter(args.out) as out, _figures_collected(out) as figures:
        if not args.no_plots:  # handed to the helper first: it draws while the files are written
            figures.draw("plot_ascent", result.arrays, result.summary, figures.paths,
                         planet_radius_m=float(result.problem.planet.radius_m))
        out.write_npz("trajectory.npz", result.arrays)
        s = result.summary
        metadata = {"title": "edla-jax ascent trajectory", "Conventions": "CF-1.8", "config": str(args.config),
                    "status": str(s.get("status")), "t_final_s": str(s.get("t_final_s"))}
        out.write_table("trajectory", ascent_table(result.arrays), _formats(args), metadata, dim="point")
        out.write_json("summary.json", result.summary)
    s, b = result.summary, result.summary["delta_v_budget"]
    print(
        f"{args.config}: {s['status']} at t = {s['t_final_s']:.1f} s, h = {s['final_altitude_m'] / 1e3:.1f} km, "
        f"v = {s['final_speed_mps']:.0f} m/s, gamma = {s['final_flight_path_deg']:.2f} deg; delta-v: characteristic "
        f"{b['characteristic_mps']:.0f}, gravity {b['gravity_loss_mps']:.0f}, drag {b['drag_loss_mps']:.0f}, "
        f"steering {b['steering_loss_mps']:.0f}, gained {b['gained_mps']:.0f} m/s (closes to {b['closure_error_fraction']:.1e})"
    )
    print(f"results in {Path(args.out).resolve()}")
    return 0


def command_figures(args) -> int:
    """``edla-jax figures --out DIR``: the lecture notes' figures, written all together (or
    not at all)."""
    from ..jobs.common import progress_bar
    from ..plots import lecture_figures

    # One step for the simulated overlays (most of the time: their compilation), one per
    # figure and one for tables.md.
    bar = progress_bar(len(lecture_figures.FIGURE_NAMES) + 2, "figures: simulating the overlays", unit="step")
    try:
        # Simulate before opening the writer: nothing is created if the simulations fail.
        overlays = lecture_figures.compute_overlays()
        bar.update()

        def path_for(name):
            bar.set_description(f"figures: {name}")
            bar.update()
            return writer.path(name)

        with ResultWriter(args.out) as writer, _figures_collected(writer):
            paths = lecture_figures.write_figures(path_for, overlays)
    finally:
        bar.close()
    print(f"wrote {len(paths)} files to {Path(args.out).resolve()}: " + ", ".join(p.name for p in paths))
    return 0
