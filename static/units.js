// Units and number formatting: owns what the service reported in /api/schema
// (the units of fields, curves, parameters, snapshot quantities, and the
// catalogue of built-in validation paths; the page hard-codes none) and how
// numbers and units are printed.

const known = { fields: {}, curve_units: {}, parameter_units: {}, snapshot_units: {}, validation_paths: {} };

export function setSchema(schema) {
  Object.assign(known, schema);
}

/** The schema entry of the experiment field at a dotted path ("material.k"), or {}. */
export function field(path) {
  return known.fields[path] || {};
}

export const curveUnit = (name) => known.curve_units[name];
export const parameterUnit = (name) => known.parameter_units[name];
export const snapshotUnit = (name) => known.snapshot_units[name];
/** A built-in validation path (description, abscissa, amplitudes, duration), or undefined. */
export const builtinPath = (name) => known.validation_paths[name];

/** A unit as printed: "kg/m^2" as kg/m², the pure number "1" as "-". */
export function unitText(unit) {
  if (unit == null) return "";
  if (unit === "1") return "-";
  return unit.replace(/\^2\b/g, "²").replace(/\^3\b/g, "³").replace(/\^-1\b/g, "⁻¹");
}

/** " [unit]" for a label or axis title, "" for a quantity without a unit. */
export function bracket(unit) {
  const text = unitText(unit);
  return text ? ` [${text}]` : "";
}

/** A number as solver/present.py's number() writes it (the page and the
 * report print every figure alike): `digits` significant digits, fixed
 * notation for 1e-3 <= |x| < 1e5, else "1.235e5"; "–" when missing. */
export function fmt(x, digits = 4) {
  if (x == null || typeof x !== "number" || !Number.isFinite(x)) return "–";
  if (x === 0) return "0";
  const a = Math.abs(x);
  if (a >= 1e-3 && a < 1e5) return x.toFixed(Math.max(0, digits - 1 - Math.floor(Math.log10(a))));
  return x.toExponential(digits - 1).replace("e+", "e");
}
