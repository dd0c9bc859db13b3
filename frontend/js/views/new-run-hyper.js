// The New run form's hyperparameters: one set of controls per algorithm (built when first shown,
// kept while the form lives), shown for the single run's algorithm or, in a sweep, folded per
// ticked algorithm.
import { h, replaceChildren } from "../dom.js";
import { buildField } from "../fields.js";

/** byName: algorithm name -> GET /api/algorithms item. */
export function buildHyperparameters(byName) {
  const element = h("div", { id: "hyperparameters" });
  const controlsByAlgorithm = new Map(); // algorithm -> Map(name -> control)

  function controlsOf(algorithmName) {
    if (!controlsByAlgorithm.has(algorithmName)) {
      const fields = byName[algorithmName]?.hyperparameters?.fields || [];
      const map = new Map();
      for (const field of fields)
        map.set(field.name, buildField(field, `hyperparameters.${algorithmName}.${field.name}`));
      controlsByAlgorithm.set(algorithmName, map);
    }
    return controlsByAlgorithm.get(algorithmName);
  }

  function section(algorithmName, collapsible) {
    const map = controlsOf(algorithmName);
    const grid = map.size
      ? h(
          "div",
          { class: "form-grid" },
          [...map.values()].map((c) => c.element),
        )
      : h("p", { class: "muted" }, `${algorithmName} has no hyperparameters.`);
    if (!collapsible) return grid;
    return h(
      "details",
      { class: "advanced", "data-algorithm": algorithmName },
      h("summary", {}, `${algorithmName} (${map.size})`),
      grid,
    );
  }

  return {
    element,
    /** Show one algorithm's controls (a single run). */
    showSingle(algorithmName) {
      replaceChildren(element, section(algorithmName, false));
    },
    /** Show the ticked algorithms' controls, each folded (a sweep). */
    showSweep(algorithmNames) {
      replaceChildren(
        element,
        algorithmNames.length
          ? algorithmNames.map((name) => section(name, true))
          : h("p", { class: "muted" }, "Pick algorithms to see their hyperparameters."),
      );
    },
    /** {values (changed from the defaults), errors} of one algorithm's controls. */
    collect(algorithmName) {
      const values = {};
      const errors = {};
      for (const [name, control] of controlsOf(algorithmName)) {
        const result = control.read();
        if (result.error) errors[control.path] = result.error;
        else if (result.value !== undefined && !control.isDefault()) values[name] = result.value;
      }
      return { values, errors };
    },
    /** Write a stored run's hyperparameters into its algorithm's controls. */
    load(algorithmName, hyperparameters) {
      for (const [name, control] of controlsOf(algorithmName))
        if (hyperparameters && name in hyperparameters) control.write(hyperparameters[name]);
    },
  };
}
