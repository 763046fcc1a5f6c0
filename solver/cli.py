"""Command line: ``biaxdem prepare | run | bench | reproduce | refit | study``.

Options map onto the fields of ``solver.config`` models (the one source of
truth); invalid values exit with status 2 and a message naming the field.
Other packages add subcommands through ``main(commands=...)``: the installed
``biaxdem`` is ``service.cli``, which adds ``serve`` (the solver never
imports the service).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from types import MappingProxyType
from typing import Callable, Mapping, Optional

from . import __version__
from .bench import run_bench
from .config import (FRICTION_FIELDS, MODEL_VARIANTS, QUICK, QUICK_WALL_SECONDS, STRAIN_NAMES, TEST_NAMES, VALIDATION_NAMES, ExperimentConfig, FitOptions, Material,
                     Numerics, PrepareConfig, StudyAxis, StudyConfig, TestConfig, experiment_config, numeric_type,
                     parse_validation_names, validate)
from .errors import BiaxdemError, ConfigError
from .export import write_vtk
from .jsonio import write_json_atomic
from .progress import ProgressBar
from .protocols import prepare, run_test
from .state import load_packing

__all__ = ["main", "Command"]

#: a subcommand another package adds: (help line, function(argv) -> exit status)
Command = tuple[str, Callable[[list], Optional[int]]]


def _experiment_config(args, **fields):
    """The experiment of ``reproduce`` and of every study point, from the
    options (``fields``: further ExperimentConfig fields, None for the default)."""
    friction = _fields(args, Material)
    return experiment_config(quick=args.quick,
                             validate=parse_validation_names(args.validate) if args.validate else (),
                             material=validate(Material, **friction) if friction else None,
                             **_fields(args, ExperimentConfig), **fields)


def _read_config(path: Path) -> ExperimentConfig:
    """An ``ExperimentConfig`` from a JSON file (a bare config, or a
    results.json whose ``config`` it takes)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--config {path}: cannot read it as JSON ({exc})") from None
    if isinstance(data, dict) and "config" in data and "kind" not in data:
        data = data["config"]
    if not isinstance(data, dict):
        raise ConfigError(f"--config {path}: expected a JSON object (an ExperimentConfig)")
    return validate(ExperimentConfig, **data)


def _cmd_prepare(args) -> int:
    material = validate(Material, **_fields(args, Material))
    # --dt-divisor is PrepareConfig's (the preparation's step only), not the packing's numerics
    numerics = validate(Numerics, **{k: v for k, v in _fields(args, Numerics).items() if k != "dt_divisor"})
    config = validate(PrepareConfig, material=material, numerics=numerics,
                      **{k: v for k, v in _fields(args, PrepareConfig).items() if k not in ("material", "numerics")})
    bar = ProgressBar("prepare")
    try:
        packing = prepare(config, progress=bar)
    finally:
        bar.close()
    packing.save(args.out)
    d = packing.provenance["diagnostics"]
    print(f"wrote {args.out}: N={packing.n} phi={d['packing_fraction']:.4f} "
          f"p={d['pressure']:.4f} N/m sigma_xx={d['sigma_xx']:.4f} sigma_yy={d['sigma_yy']:.4f} "
          f"steps={d['steps']} ({d['wall_seconds']:.1f} s)")
    return 0


def _cmd_run(args) -> int:
    packing = load_packing(args.packing)
    friction = _fields(args, Material)
    if friction:
        # e.g. a frictionless-prepared packing sheared frictionally (--mu 0.5)
        packing.material = validate(Material, **{**packing.material.model_dump(), **friction})
    test = validate(TestConfig, **_fields(args, TestConfig))
    bar = ProgressBar(args.test)
    t0 = time.perf_counter()
    try:
        curves, snapshots = run_test(packing, test, progress=bar, return_snapshots=True)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    if args.vtk is not None:
        files = write_vtk(snapshots, args.vtk, time_key=STRAIN_NAMES[args.test])
        print(f"wrote {len(files['particles'])} VTK snapshots and {files['pvd'][0]} to {args.vtk}")
    out = {
        "curves": curves,
        "snapshots": snapshots,
        "parameters": {
            "test": test.model_dump(mode="json"),
            "material": packing.material.model_dump(mode="json"),
            "numerics": packing.numerics.model_dump(mode="json"),
        },
        "provenance": {
            "biaxdem_version": __version__,
            "packing_file": str(args.packing),
            "packing": packing.provenance,
            "wall_seconds": wall,
        },
    }
    write_json_atomic(args.out, out)
    c = curves
    print(f"wrote {args.out}: {len(c['time'])} records; final eps_v={c['eps_v'][-1]:.5g} "
          f"gamma={c['gamma'][-1]:.5g} sigma_v={c['sigma_v'][-1]:.5g} N/m "
          f"sigma_dev={c['sigma_dev'][-1]:.5g} N/m ({wall:.1f} s)")
    return 0


def _cmd_bench(args) -> int:
    friction = _fields(args, Material)
    material = validate(Material, **friction) if friction else None
    result = run_bench(args.particles, args.steps, rate=args.rate, seed=args.seed,
                       packing_path=args.packing, material=material, threads=args.threads or None)
    if args.json:
        print(json.dumps(result))
    else:
        print(f"N={result['particles']} steps={result['steps']} wall={result['wall_seconds']:.3f} s "
              f"-> {result['particle_steps_per_s']:.4g} particle-steps/s "
              f"({result['ns_per_particle_step']:.2f} ns per particle-step), "
              f"{result['rebuilds']} list rebuilds, mu={result['mu']}, {result['threads']} thread(s)")
    return 0


def _cmd_reproduce(args) -> int:
    from .outputs import reproduce  # deferred: the identification imports scipy (about 2 s)

    if args.config is not None:
        given = [flag for name, flag in args.experiment_options if getattr(args, name) not in (None, False)]
        if given:
            raise ConfigError(f"--config is the whole experiment: give it without {', '.join(given)}")
        config = _read_config(args.config)
    else:
        config = _experiment_config(args, fit=_fit_options(args))
    results = reproduce(args.out, config, workers=args.workers, dask_address=args.dask, progress=True)
    _print_validation(results)
    print(f"wrote {results['files']['results']} and {results['files']['report']}")
    return 0


def _fit_options(args, base: FitOptions = FitOptions()):
    """FitOptions with ``--model`` and ``--calibrate-on`` (None when neither is given)."""
    fields = {}
    if getattr(args, "model", None) is not None:
        fields["model"] = args.model
    if getattr(args, "calibrate_on", None) is not None:
        fields["calibrate_on"] = tuple(name.strip() for name in args.calibrate_on.split(",") if name.strip())
    if not fields:
        return None
    return validate(FitOptions, **{**base.model_dump(), **fields})


def _print_validation(results: dict) -> None:
    for name, path in (results.get("validation") or {}).items():
        err, band = path.get("error") or {}, path.get("within_band") or {}
        print(f"{name}: rms error sigma_v {err.get('sigma_v', float('nan')):.3g}, sigma_dev "
              f"{err.get('sigma_dev', float('nan')):.3g} of the stress scale; inside the band "
              f"{band.get('sigma_v', float('nan')):.0%} / {band.get('sigma_dev', float('nan')):.0%}")
    models = results.get("models") or {}
    if models.get("variants"):
        from .report_models import ranking_text

        print(f"model variants (RMS sigma_v / sigma_dev of the stress scale; (c): calibrated on; "
              f"{models.get('seconds', float('nan')):.1f} s):")
        print(ranking_text(models))


def _cmd_refit(args) -> int:
    # deferred: the identification imports scipy (about 2 s)
    from .outputs import write_outputs
    from .refit import identify_from_results

    saved = json.loads((args.directory / "results.json").read_text())
    base = ExperimentConfig(**saved["config"]).fit
    result = identify_from_results(args.directory, fit=_fit_options(args, base))
    results = write_outputs(result, args.out)
    _print_validation(results)
    print(f"refitted in {result.provenance['refit']['wall_seconds']:.1f} s; wrote {results['files']['results']} "
          f"and {results['files']['report']}")
    return 0 if result.fit is not None else 2


def _cmd_study(args) -> int:
    from .study import run_study, write_study  # deferred: a study identifies the model (scipy, about 2 s)

    axes = []
    for text in args.vary:
        name, sep, values = text.partition("=")
        if not sep or not values:
            raise ConfigError(f"--vary {text!r}: give FIELD=V1,V2,... (e.g. p0=10,30,100)")
        try:
            axes.append({"field": name.strip(), "values": [float(v) for v in values.split(",") if v.strip()]})
        except ValueError:
            raise ConfigError(f"--vary {text!r}: the values must be numbers") from None
    try:
        config = StudyConfig(base=_experiment_config(args), vary=axes)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    bar = ProgressBar("biaxdem study")
    try:
        result = run_study(config, out_dir=args.out, workers=args.workers, dask_address=args.dask, progress=bar)
    finally:
        bar.close()
    files = write_study(result, args.out)
    for name, entry in result.fits.items():
        for series in entry["series"]:
            law = series["power_law"]
            if law:
                print(f"{name}: ~ {entry['against']}^{law['exponent']:.3g} +- {law['exponent_stderr']:.2g}"
                      + (f" ({law['of']})" if "of" in law else ""))
    print(f"{len(result.points)} points ({result.provenance['reused_points']} reused) in "
          f"{result.provenance['wall_seconds']:.1f} s; wrote {files['json']}, {files['csv']}, {files['html']}")
    return 0


def _option_help(field, quick=None) -> str:
    """An option's help from its field: the description, the default (and
    ``--quick``'s), the allowed range."""
    default = field.get_default(call_default_factory=True)
    notes = [] if default is None else [f"default {default}"]
    if quick is not None:
        notes.append(f"--quick {quick}")
    bounds = [f"{op} {getattr(m, attr)}" for m in field.metadata
              for attr, op in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")) if hasattr(m, attr)]
    if bounds:
        notes.append(", ".join(bounds))
    return field.description + (f" ({'; '.join(notes)})" if notes else "")


def _model_options(parser, model, names, flags=None, quick=None) -> list[tuple[str, str]]:
    """Options ``--name`` (or ``flags[name]``) for numeric fields of a config
    model, type, help, default and range from the model itself (the one
    source of truth); unset options stay None so that the model's default
    (or ``quick``'s, shown in the help) applies.  Returns (name, flag) of each."""
    added = []
    for name in names:
        field = model.model_fields[name]
        flag = (flags or {}).get(name, "--" + name.replace("_", "-"))
        parser.add_argument(flag, dest=name, type=numeric_type(field.annotation), default=None,
                            help=_option_help(field, (quick or {}).get(name)))
        added.append((name, flag))
    return added


def _variant_options(parser) -> list[tuple[str, str]]:
    """``--model`` and ``--calibrate-on``, described by FitOptions; returns (name, flag) of each."""
    fields = FitOptions.model_fields
    parser.add_argument("--model", choices=MODEL_VARIANTS, default=None,
                        help=f"{fields['model'].description} (default {fields['model'].default})")
    parser.add_argument("--calibrate-on", dest="calibrate_on", default=None, metavar="NAMES",
                        help=f"comma-separated: {fields['calibrate_on'].description} "
                             f"(default {','.join(fields['calibrate_on'].default)})")
    return [("model", "--model"), ("calibrate_on", "--calibrate-on")]


def _fields(args, model) -> dict:
    return {name: getattr(args, name) for name in model.model_fields if getattr(args, name, None) is not None}


def _experiment_options(parser) -> list[tuple[str, str]]:
    """The options of an identification experiment (``reproduce``, and every
    point of a ``study``): its sizes, the quick preset, validation paths and
    where the realizations run.  Returns the names of those that make the
    experiment (not where it runs)."""
    names = _model_options(parser, ExperimentConfig, ("n_particles", "iso_realizations", "shear_realizations"),
                           flags={"n_particles": "--particles"}, quick=QUICK)
    parser.add_argument("--quick", action="store_true",
                        help=f"the quick experiment: {QUICK['n_particles']} disks, {QUICK['iso_realizations']} + "
                             f"{QUICK['shear_realizations']} realizations, tests at twice the rate (solver.config."
                             f"QUICK; measured {QUICK_WALL_SECONDS} s on an idle 2-core machine)")
    parser.add_argument("--validate", default=None, metavar="NAMES",
                        help="validation paths: 'all' or a comma-separated list of " + ", ".join(VALIDATION_NAMES))
    parser.add_argument("--workers", type=int, default=None, metavar="W",
                        help="local worker processes for the realizations (default one per core; 0: in this "
                             "process)")
    parser.add_argument("--dask", default=None, metavar="ADDRESS", help="Dask scheduler address")
    return names + [("quick", "--quick"), ("validate", "--validate")]


#: every numeric field of the particles and the contact law
MATERIAL_OPTIONS = tuple(name for name, field in Material.model_fields.items() if numeric_type(field.annotation))


def _parser(commands: Mapping[str, Command] = MappingProxyType({})) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="biaxdem", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"biaxdem {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    pp = sub.add_parser("prepare", help="prepare an isotropic packing at p0 and save it")
    _model_options(pp, PrepareConfig, ("n_particles", "seed", "p0", "max_strain_rate", "gamma_L", "box_mass",
                                       "dt_divisor"),
                   flags={"n_particles": "--particles"})
    _model_options(pp, Material, MATERIAL_OPTIONS)
    _model_options(pp, Numerics, ("dt",))
    pp.add_argument("--out", type=Path, required=True, help="output packing (.npz)")
    pp.set_defaults(func=_cmd_prepare)

    pr = sub.add_parser("run", help="run an element test from a packing")
    pr.add_argument("--packing", type=Path, required=True)
    pr.add_argument("--test", choices=TEST_NAMES, required=True)
    _model_options(pr, TestConfig, ("strain", "duration", "n_records", "snapshots"), flags={"n_records": "--records"})
    pr.add_argument("--vtk", type=Path, default=None, metavar="DIR", help="write the snapshots for ParaView here")
    pr.add_argument("--out", type=Path, required=True, help="output JSON")
    # friction of the test, replacing the packing's (prepared frictionless, sheared frictional)
    _model_options(pr, Material, FRICTION_FIELDS)
    pr.set_defaults(func=_cmd_run)

    pb = sub.add_parser("bench", help="time pure shear of the paper's dense state")
    pb.add_argument("--particles", type=int, default=1000)
    pb.add_argument("--steps", type=int, default=50000)
    pb.add_argument("--rate", type=float, default=0.2, help="true strain rate of each axis [1/s]")
    pb.add_argument("--seed", type=int, default=0)
    pb.add_argument("--packing", type=Path, default=None, help="use this packing instead of preparing one")
    pb.add_argument("--json", action="store_true", help="one JSON line with particle_steps_per_s")
    pb.add_argument("--threads", type=int, default=1,
                    help="threads of the walk of a large packing (default 1: a per-core figure; 0: all cores)")
    _model_options(pb, Material, FRICTION_FIELDS)
    pb.set_defaults(func=_cmd_bench)

    px = sub.add_parser("reproduce", help="the paper's whole experiment, with report")
    px.add_argument("--out", type=Path, required=True, metavar="DIR",
                    help="output directory: results.json, the CSV files, realizations.npz and report.html")
    px.add_argument("--config", type=Path, default=None, metavar="JSON",
                    help="the whole experiment as an ExperimentConfig in JSON (or a results.json, whose config it "
                         "takes), instead of the options that make one")
    made_of = (_experiment_options(px) + _model_options(px, Material, FRICTION_FIELDS)
               + _model_options(px, ExperimentConfig, ("prepare_mu",)) + _variant_options(px))
    px.set_defaults(func=_cmd_reproduce, experiment_options=made_of)

    pf = sub.add_parser("refit", help="identify and rank the model variants again from a saved experiment")
    pf.add_argument("directory", type=Path, help="an experiment's output directory (results.json, realizations.npz)")
    pf.add_argument("--out", type=Path, required=True, help="where the refitted outputs go")
    _variant_options(pf)
    pf.set_defaults(func=_cmd_refit)

    ps = sub.add_parser("study", help="a parameter study: identifications over a grid of one or two fields")
    axes = next(m.max_length for m in StudyConfig.model_fields["vary"].metadata if hasattr(m, "max_length"))
    ps.add_argument("--vary", action="append", required=True, metavar="FIELD=V1,V2,...",
                    help=f"{StudyAxis.model_fields['field'].description}, and its values; at most {axes} times")
    _experiment_options(ps)
    ps.add_argument("--out", type=Path, required=True, help="study directory (computed points are cached here)")
    ps.set_defaults(func=_cmd_study)

    for name, (summary, _) in commands.items():
        # their options are their own (`biaxdem NAME --help` reaches them)
        sub.add_parser(name, add_help=False, help=summary)
    return p


def main(argv=None, commands: Mapping[str, Command] = MappingProxyType({})) -> int:
    """Run ``biaxdem`` on ``argv`` (default ``sys.argv[1:]``); returns the exit status.

    ``commands`` adds subcommands by name: (help line, function(argv) -> exit
    status); such a subcommand gets the rest of ``argv`` unparsed.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] and argv[0] in commands:
        return commands[argv[0]][1](argv[1:]) or 0
    args = _parser(commands).parse_args(argv)
    try:
        return args.func(args)
    except BiaxdemError as exc:
        print(f"biaxdem {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
