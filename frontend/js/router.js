// Hash routes (#/runs, #/runs/12, #/compare?ids=1,2, #/new, #/studies, #/studies/3): every view has a shareable URL.

export function currentRoute() {
  const hash = window.location.hash.replace(/^#/, "") || "/runs";
  const [pathPart, queryPart = ""] = hash.split("?");
  const segments = pathPart.split("/").filter(Boolean);
  return { segments, params: new URLSearchParams(queryPart), path: pathPart };
}

export function navigate(path) {
  if (window.location.hash === `#${path}`) {
    window.dispatchEvent(new HashChangeEvent("hashchange"));
  } else {
    window.location.hash = path;
  }
}

/**
 * Rewrite the current URL's query without re-rendering the view (filters, sort, selection):
 * a reload or a shared link then shows the same state.
 */
export function replaceQuery(params) {
  const { path } = currentRoute();
  const search = new URLSearchParams();
  for (const [key, value] of Object.entries(params)) {
    if (
      value === undefined
      || value === null
      || value === ""
      || (Array.isArray(value) && !value.length)
    )
      continue;
    search.set(key, Array.isArray(value) ? value.join(",") : String(value));
  }
  const text = search.toString().replace(/%2C/g, ",");
  const url = `#${path}${text ? `?${text}` : ""}`;
  if (window.location.hash !== url) history.replaceState(null, "", url);
}

/** "1,2, 3" -> [1, 2, 3]: positive integers only, duplicates removed, order kept. */
export function parseIdList(text) {
  const seen = new Set();
  for (const token of String(text || "").split(/[\s,]+/)) {
    if (/^\d+$/.test(token)) seen.add(Number(token));
  }
  return [...seen];
}
