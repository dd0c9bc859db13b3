// scenario.path of a stored config. Configs stored before paths had kinds hold the sine's
// path_amplitude_m / path_period_m instead, and the API returns stored runs as stored: this is
// the one place the dashboard reads them (the server's copy is worker/config/paths.py,
// migrate_sine_fields, applied to what it validates).

/** The run's path as {kind, ...}, or undefined when the scenario names none. */
export function scenarioPath(scenario) {
  if (!scenario || typeof scenario !== "object") return undefined;
  if (scenario.path && typeof scenario.path === "object") return scenario.path;
  if (scenario.path_amplitude_m === undefined && scenario.path_period_m === undefined)
    return undefined;
  const path = { kind: "sine" };
  if (scenario.path_amplitude_m !== undefined) path.amplitude_m = scenario.path_amplitude_m;
  if (scenario.path_period_m !== undefined) path.period_m = scenario.path_period_m;
  return path;
}
