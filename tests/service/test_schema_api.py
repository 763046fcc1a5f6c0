"""GET /api/schema: the units, descriptions and ranges the page shows come from
the solver's models, and no default is repeated outside /api/defaults."""
from __future__ import annotations

from solver.config import PARAMETER_UNITS, ExperimentConfig
from solver.measure import CURVE_UNITS


def _leaves(tree, prefix=""):
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from _leaves(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}"


def test_schema_describes_every_default_field(client):
    schema = client.get("/api/schema").json()
    defaults = client.get("/api/defaults").json()
    assert set(schema["fields"]) == set(_leaves(defaults))
    assert all("default" not in f for f in schema["fields"].values())  # defaults: /api/defaults only


def test_schema_units_and_ranges_are_the_models(client):
    fields = client.get("/api/schema").json()["fields"]
    material = ExperimentConfig.model_fields["material"].annotation.model_fields
    assert fields["p0"]["unit"] == "N/m" and fields["p0"]["exclusive_minimum"] == 0
    assert fields["material.k"]["unit"] == "N/m" and fields["material.k"]["description"] == material["k"].description
    assert fields["material.gamma_p"]["unit"] == "N s/m" and fields["material.rho"]["unit"] == "kg/m^2"
    assert "unit" not in fields["n_particles"] and fields["n_particles"]["type"] == "integer"
    assert fields["n_particles"]["minimum"] == 2 and isinstance(fields["seed"]["maximum"], int)
    assert fields["kind"]["choices"] == ["isotropic", "pure_shear", "identification"]
    assert fields["isotropic.duration"]["unit"] == "s" and fields["isotropic.duration"]["nullable"]


def test_schema_says_what_a_null_strain_means(client):
    fields = client.get("/api/schema").json()["fields"]
    default = ExperimentConfig()
    for test in ("isotropic", "pure_shear"):
        leg = getattr(default, test).resolved_legs()[0]
        assert fields[f"{test}.strain"]["null_means"] == leg.d_eps_xx
        assert fields[f"{test}.duration"]["null_means"] == leg.duration


def test_schema_result_units(client):
    schema = client.get("/api/schema").json()
    assert schema["curve_units"] == CURVE_UNITS and schema["parameter_units"] == PARAMETER_UNITS
    assert {schema["snapshot_units"][k] for k in ("pos", "force", "time", "sigma_v")} == {"m", "N", "s", "N/m"}


def test_page_modules_are_served_as_javascript(client):
    for name in ("app.js", "api.js", "form.js", "plots.js", "validation.js", "packing.js", "runs.js", "units.js"):
        response = client.get(f"/static/{name}")
        assert response.status_code == 200 and response.headers["content-type"].startswith("text/javascript")
    for name in ("__init__.py", "nothere.js", "..%2Fservice%2Fapp.py"):
        assert client.get(f"/static/{name}").status_code == 404


def test_schema_lists_the_builtin_validation_paths(client):
    from solver.config import BUILTIN_PATHS

    paths = client.get("/api/schema").json()["validation_paths"]
    assert list(paths) == list(BUILTIN_PATHS)  # the solver's catalogue, in its order
    for name, (amplitude, secondary, duration, abscissa, description) in BUILTIN_PATHS.items():
        assert paths[name]["description"] == description and paths[name]["abscissa"] == abscissa
        assert (paths[name]["amplitude"], paths[name]["duration"]) == (amplitude, duration)
        assert paths[name].get("secondary_amplitude") == secondary
