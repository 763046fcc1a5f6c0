"""Command line: ``biaxdem prepare | run | bench | reproduce | refit | study | serve``.

Options map onto the fields of ``solver.config`` models (the one source of
truth); invalid values exit with status 2 and a message naming the field.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from . import __version__
from .config import MODEL_VARIANTS, FitOptions, Material, Numerics, PrepareConfig
from .errors import ConfigError
from .paths import VALIDATION_NAMES
from .jsonio import write_json_atomic
from .progress import ProgressBar

__all__ = ["main"]


def _cmd_prepare(args) -> int:
    from .config import validate
    from .protocols import prepare

    material = validate(Material, **_fields(args, Material))
    numerics = validate(Numerics, **_fields(args, Numerics))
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
    from .config import TestConfig, validate
    from .protocols import run_test
    from .state import load_packing

    packing = load_packing(args.packing)
    friction = _fields(args, Material)
    if friction:
        # e.g. a frictionless-prepared packing sheared frictionally (--mu 0.5)
        packing.material = validate(Material, **{**packing.material.model_dump(), **friction})
    fields = {"test": args.test, "n_records": args.records, "snapshots": args.snapshots}
    if args.strain is not None:
        fields["strain"] = args.strain
    if args.duration is not None:
        fields["duration"] = args.duration
    test = validate(TestConfig, **fields)
    bar = ProgressBar(args.test)
    t0 = time.perf_counter()
    try:
        curves, snapshots = run_test(packing, test, progress=bar, return_snapshots=True)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    if args.vtk is not None:
        from .export import write_vtk

        files = write_vtk(snapshots, args.vtk, time_key="gamma" if args.test == "pure_shear" else "eps_v")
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
    from .bench import run_bench

    from .config import validate

    friction = _fields(args, Material)
    material = validate(Material, **friction) if friction else None
    result = run_bench(args.particles, args.steps, rate=args.rate, seed=args.seed,
                       packing_path=args.packing, material=material)
    if args.json:
        print(json.dumps(result))
    else:
        print(f"N={result['particles']} steps={result['steps']} wall={result['wall_seconds']:.3f} s "
              f"-> {result['particle_steps_per_s']:.4g} particle-steps/s "
              f"({result['ns_per_particle_step']:.2f} ns per particle-step), "
              f"{result['rebuilds']} list rebuilds, mu={result['mu']}")
    return 0


def _cmd_reproduce(args) -> int:
    from .outputs import reproduce
    from .paths import parse_validation_names

    from .config import validate as validate_model

    validate = parse_validation_names(args.validate) if args.validate else ()
    friction = _fields(args, Material)
    material = validate_model(Material, **friction) if friction else None
    results = reproduce(args.out, particles=args.particles, iso_realizations=args.iso_realizations,
                        shear_realizations=args.shear_realizations, workers=args.workers,
                        dask_address=args.dask, quick=args.quick, progress=True, validate=validate,
                        material=material, prepare_mu=args.prepare_mu, fit=_fit_options(args))
    _print_validation(results)
    print(f"wrote {results['files']['results']} and {results['files']['report']}")
    return 0


def _fit_options(args, base: FitOptions = FitOptions()):
    """FitOptions with ``--model`` and ``--calibrate-on`` (None when neither is given)."""
    from .config import validate

    fields = {}
    if args.model is not None:
        fields["model"] = args.model
    if args.calibrate_on is not None:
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
    import json as _json

    from .config import ExperimentConfig
    from .outputs import write_outputs
    from .refit import identify_from_results

    saved = _json.loads((args.directory / "results.json").read_text())
    base = ExperimentConfig(**saved["config"]).fit
    result = identify_from_results(args.directory, fit=_fit_options(args, base))
    results = write_outputs(result, args.out)
    _print_validation(results)
    print(f"refitted in {result.provenance['refit']['wall_seconds']:.1f} s; wrote {results['files']['results']} "
          f"and {results['files']['report']}")
    return 0 if result.fit is not None else 2


def _cmd_study(args) -> int:
    from .outputs import experiment_config
    from .paths import parse_validation_names
    from .progress import ProgressBar
    from .study import StudyConfig, run_study, write_study

    axes = []
    for text in args.vary:
        name, sep, values = text.partition("=")
        if not sep or not values:
            raise ConfigError(f"--vary {text!r}: give FIELD=V1,V2,... (e.g. p0=10,30,100)")
        try:
            axes.append({"field": name.strip(), "values": [float(v) for v in values.split(",") if v.strip()]})
        except ValueError:
            raise ConfigError(f"--vary {text!r}: the values must be numbers") from None
    validate = parse_validation_names(args.validate) if args.validate else ()
    base = experiment_config(args.particles, args.iso_realizations, args.shear_realizations, quick=args.quick,
                             validate=validate)
    try:
        config = StudyConfig(base=base, vary=axes)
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


def _model_options(parser, model, names) -> None:
    """Options ``--name`` for float fields of a config model, help and default
    from the model itself (the one source of truth); unset options stay None
    so that the model's default applies."""
    for name in names:
        field = model.model_fields[name]
        default = field.get_default(call_default_factory=True)
        parser.add_argument("--" + name.replace("_", "-"), dest=name, type=float, default=None,
                            help=f"{field.description} (default {default})")


def _variant_options(parser) -> None:
    """``--model`` and ``--calibrate-on``, described by FitOptions."""
    fields = FitOptions.model_fields
    parser.add_argument("--model", choices=MODEL_VARIANTS, default=None,
                        help=f"{fields['model'].description} (default {fields['model'].default})")
    parser.add_argument("--calibrate-on", dest="calibrate_on", default=None, metavar="NAMES",
                        help=f"comma-separated: {fields['calibrate_on'].description} "
                             f"(default {','.join(fields['calibrate_on'].default)})")


def _fields(args, model) -> dict:
    return {name: getattr(args, name) for name in model.model_fields if getattr(args, name, None) is not None}


FRICTION_OPTIONS = ("mu", "k_t", "gamma_t", "gamma_r")
MATERIAL_OPTIONS = ("k", "gamma_p", "gamma_b", "rho", "r_min", "r_max") + FRICTION_OPTIONS


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="biaxdem", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"biaxdem {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    pp = sub.add_parser("prepare", help="prepare an isotropic packing at p0 and save it")
    for flag, name, kind in (("--particles", "n_particles", int), ("--seed", "seed", int), ("--p0", "p0", float)):
        field = PrepareConfig.model_fields[name]
        pp.add_argument(flag, dest=name, type=kind, default=None, help=f"{field.description} (default {field.default})")
    _model_options(pp, PrepareConfig, ("max_strain_rate", "gamma_L", "box_mass"))
    _model_options(pp, Material, MATERIAL_OPTIONS)
    _model_options(pp, Numerics, ("dt",))
    pp.add_argument("--out", type=Path, required=True, help="output packing (.npz)")
    pp.set_defaults(func=_cmd_prepare)

    pr = sub.add_parser("run", help="run an element test from a packing")
    pr.add_argument("--packing", type=Path, required=True)
    pr.add_argument("--test", choices=["isotropic", "pure_shear"], required=True)
    pr.add_argument("--strain", type=float, default=None, help="target eps_v or gamma (default 0.01 / 0.1)")
    pr.add_argument("--duration", type=float, default=None, help="time T to reach it [s] (default 1 / 5)")
    pr.add_argument("--records", type=int, default=200, help="recorded points")
    pr.add_argument("--snapshots", type=int, default=0, help="packing snapshots K, evenly spaced (<= 50)")
    pr.add_argument("--vtk", type=Path, default=None, metavar="DIR", help="write the snapshots for ParaView here")
    pr.add_argument("--out", type=Path, required=True, help="output JSON")
    # friction of the test, replacing the packing's (prepared frictionless, sheared frictional)
    _model_options(pr, Material, FRICTION_OPTIONS)
    pr.set_defaults(func=_cmd_run)

    pb = sub.add_parser("bench", help="time pure shear of the paper's dense state")
    pb.add_argument("--particles", type=int, default=1000)
    pb.add_argument("--steps", type=int, default=50000)
    pb.add_argument("--rate", type=float, default=0.2, help="true strain rate of each axis [1/s]")
    pb.add_argument("--seed", type=int, default=0)
    pb.add_argument("--packing", type=Path, default=None, help="use this packing instead of preparing one")
    pb.add_argument("--json", action="store_true", help="one JSON line with particle_steps_per_s")
    _model_options(pb, Material, FRICTION_OPTIONS)
    pb.set_defaults(func=_cmd_bench)

    px = sub.add_parser("reproduce", help="the paper's whole experiment, with report")
    px.add_argument("--out", type=Path, required=True)
    px.add_argument("--particles", type=int, default=None, help="disks per realization (default 1000; --quick 500)")
    px.add_argument("--iso-realizations", type=int, default=None, help="default 10 (--quick 2)")
    px.add_argument("--shear-realizations", type=int, default=None, help="default 100 (--quick 8)")
    px.add_argument("--workers", type=int, default=None)
    px.add_argument("--dask", default=None, metavar="ADDRESS", help="Dask scheduler address")
    px.add_argument("--quick", action="store_true", help="small version (about two minutes)")
    px.add_argument("--validate", default=None, metavar="NAMES",
                    help="validation paths: 'all' or a comma-separated list of " + ", ".join(VALIDATION_NAMES))
    _model_options(px, Material, FRICTION_OPTIONS)
    px.add_argument("--prepare-mu", dest="prepare_mu", type=float, default=None,
                    help="friction coefficient of the preparation only (default: --mu; 0 prepares "
                         "frictionless packings that the tests then shear with --mu)")
    _variant_options(px)
    px.set_defaults(func=_cmd_reproduce)

    pf = sub.add_parser("refit", help="identify and rank the model variants again from a saved experiment")
    pf.add_argument("directory", type=Path, help="an experiment's output directory (results.json, realizations.npz)")
    pf.add_argument("--out", type=Path, required=True, help="where the refitted outputs go")
    _variant_options(pf)
    pf.set_defaults(func=_cmd_refit)

    ps = sub.add_parser("study", help="a parameter study: identifications over a grid of one or two fields")
    ps.add_argument("--vary", action="append", required=True, metavar="FIELD=V1,V2,...",
                    help="a varied numeric field of the experiment config by its dotted path (p0, n_particles, "
                         "material.r_max, ...) and its values; once or twice")
    ps.add_argument("--particles", type=int, default=None, help="disks per realization (default 1000; --quick 500)")
    ps.add_argument("--iso-realizations", type=int, default=None, help="default 10 (--quick 2)")
    ps.add_argument("--shear-realizations", type=int, default=None, help="default 100 (--quick 8)")
    ps.add_argument("--validate", default=None, metavar="NAMES", help="validation paths at every point")
    ps.add_argument("--workers", type=int, default=None)
    ps.add_argument("--dask", default=None, metavar="ADDRESS", help="Dask scheduler address")
    ps.add_argument("--quick", action="store_true", help="the quick experiment at every point")
    ps.add_argument("--out", type=Path, required=True, help="study directory (computed points are cached here)")
    ps.set_defaults(func=_cmd_study)

    # options of `serve` are those of `python -m service` (see `biaxdem serve --help`)
    sub.add_parser("serve", add_help=False, help="start the service (run queue, API and page): "
                   "[--host H] [--port P] [--data-dir DIR] ...")
    return p


def main(argv=None) -> int:
    from .errors import BiaxdemError

    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["serve"]:
        from service.__main__ import main as serve_main

        return serve_main(argv[1:]) or 0
    args = _parser().parse_args(argv)
    try:
        return args.func(args)
    except BiaxdemError as exc:
        print(f"biaxdem {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
