// The New run form's config sections (Budget and evaluation, Scenario, MPC, Safety), generated
// from run_config.fields of GET /api/algorithms. A discriminated union (backend/form_schema.py,
// e.g. scenario.path: sine, double lane change, ...) shows its selector and only the selected
// kind's fields, and is sent as one object of the kind and its fields.
import { buildField, getPath, setPath } from "../fields.js";
import { scenarioPath } from "../scenario-path.js";

// evaluation.* (action selection, validation and test starts) sit with the budget fields.
const SECTION_OF_PREFIX = {
  scenario: "Scenario",
  mpc: "MPC",
  evaluation: "Budget",
  observation: "Safety",
  guard: "Safety",
};

function parentPath(name) {
  return name.slice(0, Math.max(0, name.lastIndexOf(".")));
}

export function lastPart(name) {
  return name.slice(name.lastIndexOf(".") + 1);
}

function unionKind(union) {
  return union.selector ? union.selector.read().value : undefined;
}

/** Show the selected kind's fields of `union`, hide the other kinds'. */
function showUnionKind(union) {
  const kind = unionKind(union);
  for (const { field, control } of union.entries)
    control.element.hidden = union.selector ? !field.variants.includes(kind) : false;
}

/** `union` into `target` as {kind, ...that kind's fields}; left out while all at defaults. */
function collectUnion(union, target, errors) {
  if (!union.selector) return;
  const kind = unionKind(union);
  const active = union.entries.filter(({ field }) => field.variants.includes(kind));
  if (union.selector.isDefault() && active.every(({ control }) => control.isDefault())) return;
  const value = { [lastPart(union.selectorField.name)]: kind };
  for (const { field, control, key } of active) {
    const result = control.read();
    if (result.error) errors[control.path] = result.error;
    else if (result.value !== undefined) value[key] = result.value;
    else if (field.default === null && !field.nullable) errors[control.path] = "required";
  }
  setPath(target, union.prefix, value);
}

/** The container of a union's field an API error names: `scenario.path.waypoints.points.3`
 * (pydantic puts the kind in the location) or `scenario.path.points`. */
function unionContainer(unions, key) {
  for (const union of unions.values()) {
    if (!union.selector) continue;
    if (key === union.prefix) return union.selector.element;
    if (!key.startsWith(`${union.prefix}.`)) continue;
    const rest = key.slice(union.prefix.length + 1).split(".");
    const kinds = union.selectorField.enum || [];
    const kind = kinds.includes(rest[0]) ? rest.shift() : unionKind(union);
    const entry = union.entries.find(
      ({ field, key: name }) => name === rest[0] && field.variants.includes(kind),
    );
    return entry ? entry.control.element : union.selector.element;
  }
  return null;
}

/** A union's value in a stored config (scenario.path also from the sine fields of old ones). */
function storedUnionValue(config, union) {
  return union.prefix === "scenario.path"
    ? scenarioPath(config.scenario)
    : getPath(config, union.prefix);
}

function addUnionField(unions, field, unionPrefix, nameCounts) {
  if (!unions.has(unionPrefix))
    unions.set(unionPrefix, { prefix: unionPrefix, selector: null, entries: [] });
  const union = unions.get(unionPrefix);
  const tagged = Array.isArray(field.variants);
  // A name two kinds declare differently is listed once per kind: distinct controls.
  const path =
    tagged && nameCounts[field.name] > 1 ? `${field.name}@${field.variants.join("+")}` : field.name;
  // The selector is labelled after its union: "Path kind", not "Kind".
  const label = tagged ? undefined : `${lastPart(unionPrefix)}_${lastPart(field.name)}`;
  const control = buildField(field, path, { label });
  if (tagged) {
    control.element.dataset.variants = field.variants.join(" ");
    union.entries.push({ field, control, key: lastPart(field.name) });
  } else {
    union.selector = control;
    union.selectorField = field;
    control.input.addEventListener("change", () => showUnionKind(union));
  }
  return control;
}

/**
 * The config fields other than rho_c and seed, by section. Returns {sections (name -> elements),
 * controls (path -> control), collect(target, {skip}) (values changed from their defaults into
 * target; returns client-side errors), container(key) (a union field's container for an API
 * error), load(config) (a stored run's values)}.
 */
export function buildConfigSections(configFields) {
  // A discriminated union's fields are tagged with `variants`, the kinds they belong to; its
  // selector is the one field under the same parent without tags. Union fields are kept apart
  // from `controls`: collectUnion sends the selected kind's only.
  const unionPrefixes = new Set(
    configFields.filter((f) => Array.isArray(f.variants)).map((f) => parentPath(f.name)),
  );
  const nameCounts = {};
  for (const field of configFields) nameCounts[field.name] = (nameCounts[field.name] || 0) + 1;
  const controls = new Map();
  const unions = new Map(); // union path -> {prefix, selector, selectorField, entries}
  const sections = { Budget: [], Scenario: [], MPC: [], Safety: [] };
  for (const field of configFields) {
    if (field.name === "rho_c" || field.name === "seed") continue;
    const prefix = field.name.includes(".") ? field.name.split(".")[0] : "";
    const section = SECTION_OF_PREFIX[prefix] || (prefix ? null : "Budget");
    if (!section) continue;
    const unionPrefix = unionPrefixes.has(parentPath(field.name)) ? parentPath(field.name) : null;
    const control = unionPrefix
      ? addUnionField(unions, field, unionPrefix, nameCounts)
      : buildField(field, field.name);
    if (!unionPrefix) controls.set(field.name, control);
    sections[section].push(control.element);
  }
  for (const union of unions.values()) showUnionKind(union);

  function collect(target, { skip = [] } = {}) {
    const errors = {};
    for (const [path, control] of controls) {
      if (skip.includes(path)) continue;
      const result = control.read();
      if (result.error) {
        errors[path] = result.error;
        continue;
      }
      if (result.value === undefined || (control.isDefault() && path !== "total_steps")) continue;
      setPath(target, path, result.value);
    }
    for (const union of unions.values()) collectUnion(union, target, errors);
    return errors;
  }

  function load(config) {
    for (const [path, control] of controls) {
      const value = getPath(config, path);
      if (value !== undefined) control.write(value);
    }
    for (const union of unions.values()) {
      const value = storedUnionValue(config, union);
      if (!union.selector || !value || typeof value !== "object") continue;
      const selectorKey = lastPart(union.selectorField.name);
      if (value[selectorKey] !== undefined) union.selector.write(value[selectorKey]);
      const kind = unionKind(union);
      for (const { field, control, key } of union.entries)
        if (field.variants.includes(kind) && value[key] !== undefined) control.write(value[key]);
      showUnionKind(union);
    }
  }

  return { sections, controls, collect, container: (key) => unionContainer(unions, key), load };
}
