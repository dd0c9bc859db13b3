// Form inputs generated from the API's field descriptions (GET /api/algorithms):
// {name, type, default, minimum, maximum, exclusive_minimum, exclusive_maximum, enum,
//  items_type, min_items, max_items, nullable, description, variants}. An array of arrays
// (items_type "array": waypoints [[l_x, l_y], ...]) is a textarea of one "x, y" pair per line.
import { h } from "./dom.js";
import { parseNumberList } from "./stats.js";

const UNIT_SUFFIXES = [
  ["_s", "s"],
  ["_m2", "m²"],
  ["_m", "m"],
  ["_nm", "N·m"],
  ["_rad", "rad"],
  ["_deg", "°"],
];

function sentenceCase(text) {
  return text.charAt(0).toUpperCase() + text.slice(1);
}

/** "episode_duration_s" -> ["Episode duration", "s"] */
export function humanLabel(name) {
  const last = name.split(".").pop();
  for (const [suffix, unit] of UNIT_SUFFIXES) {
    if (last.endsWith(suffix) && last.length > suffix.length) {
      return [sentenceCase(last.slice(0, -suffix.length).replace(/_/g, " ")), unit];
    }
  }
  return [sentenceCase(last.replace(/_/g, " ")), ""];
}

function boundsText(field) {
  const parts = [];
  if (field.minimum !== null && field.minimum !== undefined) parts.push(`≥ ${field.minimum}`);
  if (field.exclusive_minimum !== null && field.exclusive_minimum !== undefined)
    parts.push(`> ${field.exclusive_minimum}`);
  if (field.maximum !== null && field.maximum !== undefined) parts.push(`≤ ${field.maximum}`);
  if (field.exclusive_maximum !== null && field.exclusive_maximum !== undefined)
    parts.push(`< ${field.exclusive_maximum}`);
  return parts.join(", ");
}

function formatDefault(value) {
  if (value === null || value === undefined) return "";
  if (Array.isArray(value)) {
    if (value.some(Array.isArray))
      return value.map((row) => (Array.isArray(row) ? row.join(", ") : String(row))).join("\n");
    return value.join(", ");
  }
  return String(value);
}

function isPairList(field) {
  return field.type === "array" && field.items_type === "array";
}

/**
 * Waypoints as typed: one "x, y" pair per line (commas, spaces or tabs between; blank lines
 * and lines starting with # are skipped), or JSON [[x, y], ...]. Returns [[x, y], ...]; throws
 * an Error naming the line (or the JSON entry) that is not a pair of numbers.
 */
export function parsePairs(text) {
  const raw = String(text).trim();
  if (raw.startsWith("[")) {
    let parsed;
    try {
      parsed = JSON.parse(raw);
    } catch (jsonError) {
      throw new Error(`not valid JSON: ${jsonError.message}`);
    }
    if (!Array.isArray(parsed)) throw new Error("JSON must be a list of [x, y] pairs");
    parsed.forEach((pair, index) => {
      const ok =
        Array.isArray(pair)
        && pair.length === 2
        && pair.every((v) => typeof v === "number" && Number.isFinite(v));
      if (!ok) throw new Error(`entry ${index + 1}: expected [x, y] with two numbers`);
    });
    return parsed;
  }
  const pairs = [];
  raw.split(/\r?\n/).forEach((line, index) => {
    const content = line.trim();
    if (!content || content.startsWith("#")) return;
    const tokens = content
      .replace(/^[[(]|[\])]$/g, "")
      .split(/[\s,;]+/)
      .filter(Boolean);
    const values = tokens.map(Number);
    if (tokens.length !== 2 || !values.every(Number.isFinite))
      throw new Error(`line ${index + 1}: expected "x, y", got "${content}"`);
    pairs.push(values);
  });
  return pairs;
}

/**
 * A labelled input for `field`, identified by `path` (the dotted name the API uses in 422s).
 * Returns {element, read(), write(value), isDefault()} where read() returns {value} or
 * {error} (client-side parse error) and `undefined` value means "leave out".
 */
export function buildField(field, path, { label, value } = {}) {
  const id = `f-${path}`;
  const [text, unit] = humanLabel(label || field.name);
  const initial = value === undefined ? field.default : value;
  let input;
  if (field.type === "boolean") {
    input = h("input", { type: "checkbox", id, name: path, checked: Boolean(initial) });
  } else if (field.enum?.length) {
    input = h(
      "select",
      { id, name: path },
      field.enum.map((option) =>
        h("option", { value: option, selected: option === initial }, option),
      ),
    );
  } else if (isPairList(field)) {
    input = h("textarea", {
      id,
      name: path,
      rows: 6,
      spellcheck: "false",
      placeholder: "one pair per line: 0, 0\n50, 2\n100, 0   (or JSON [[0, 0], [50, 2], …])",
    });
    input.value = formatDefault(initial);
  } else if (field.type === "integer" || field.type === "number") {
    input = h("input", {
      type: "number",
      id,
      name: path,
      value: formatDefault(initial),
      step: field.type === "integer" ? "1" : "any",
      placeholder: field.nullable ? "off" : "",
    });
  } else {
    input = h("input", {
      type: "text",
      id,
      name: path,
      value: formatDefault(initial),
      spellcheck: "false",
      placeholder: field.type === "array" ? "comma separated" : "",
    });
  }
  const helpParts = [field.description, boundsText(field)].filter(Boolean);
  const error = h("span", {
    class: "field-error",
    id: `${id}-error`,
    hidden: true,
    "aria-live": "polite",
  });
  input.setAttribute("aria-describedby", `${id}-error`);
  const labelNode = h(
    "span",
    { class: "field-label" },
    text,
    unit ? h("span", { class: "unit" }, ` (${unit})`) : null,
  );
  const element =
    field.type === "boolean"
      ? h(
          "div",
          { class: "field", "data-field": path },
          h("label", { class: "field-check", for: id }, input, labelNode),
          helpParts.length ? h("span", { class: "field-help" }, helpParts.join(" · ")) : null,
          error,
        )
      : h(
          "div",
          { class: isPairList(field) ? "field field-wide" : "field", "data-field": path },
          h("label", { for: id }, labelNode),
          input,
          helpParts.length ? h("span", { class: "field-help" }, helpParts.join(" · ")) : null,
          error,
        );

  function read() {
    if (field.type === "boolean") return { value: input.checked };
    const raw = input.value.trim();
    if (raw === "") return { value: field.nullable ? null : undefined };
    if (field.enum?.length) return { value: raw };
    if (field.type === "integer" || field.type === "number") {
      const number = Number(raw);
      // Sent as typed so the API's own validation (and its message) applies to bad values.
      return { value: Number.isFinite(number) ? number : raw };
    }
    if (isPairList(field)) {
      try {
        const pairs = parsePairs(raw);
        return pairs.length ? { value: pairs } : { value: field.nullable ? null : undefined };
      } catch (parseError) {
        return { error: parseError.message };
      }
    }
    if (field.type === "array") {
      try {
        return { value: parseNumberList(raw, { integers: field.items_type === "integer" }) };
      } catch (parseError) {
        return { error: parseError.message };
      }
    }
    return { value: raw };
  }

  function write(newValue) {
    if (field.type === "boolean") input.checked = Boolean(newValue);
    else input.value = formatDefault(newValue);
  }

  function isDefault() {
    const current = read();
    if (current.error) return false;
    if (current.value === undefined) return true;
    return JSON.stringify(current.value) === JSON.stringify(field.default ?? null);
  }

  return { element, input, read, write, isDefault, path };
}

/** Show `message` beside the field (or clear it with null). */
export function setFieldError(container, message) {
  const input = container.querySelector("input, select, textarea");
  const error = container.querySelector(".field-error");
  if (!error) return;
  error.textContent = message || "";
  error.hidden = !message;
  if (input) input.setAttribute("aria-invalid", message ? "true" : "false");
}

/** Set a nested value: setPath(obj, "scenario.dt_s", 0.1). */
export function setPath(target, path, value) {
  const parts = path.split(".");
  let node = target;
  for (const part of parts.slice(0, -1)) {
    if (typeof node[part] !== "object" || node[part] === null) node[part] = {};
    node = node[part];
  }
  node[parts[parts.length - 1]] = value;
}

export function getPath(source, path) {
  return path
    .split(".")
    .reduce((node, part) => (node === null || node === undefined ? undefined : node[part]), source);
}

/** "a, b ,c" -> ["a", "b", "c"]: a comma-separated tags input (tags cannot contain commas). */
export function parseTags(text) {
  return String(text || "")
    .split(",")
    .map((tag) => tag.trim())
    .filter(Boolean);
}
