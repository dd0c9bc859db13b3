// Tiny DOM helpers. Every user-provided string goes through text nodes (never innerHTML),
// so a run named "<img onerror=...>" shows as text.

/**
 * h("button", {class: "btn", onclick: fn, dataset: {id: 3}}, "Label", childNode)
 * Attribute values of false/null/undefined are left out; `true` sets an empty attribute.
 */
export function h(tag, attrs = {}, ...children) {
  const element = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === false || value === null || value === undefined) continue;
    if (key === "class") element.className = value;
    else if (key === "dataset") Object.assign(element.dataset, value);
    else if (key === "style" && typeof value === "object") Object.assign(element.style, value);
    else if (key.startsWith("on") && typeof value === "function")
      element.addEventListener(key.slice(2), value);
    else if (key === "value") element.value = value;
    else if (key === "checked") element.checked = Boolean(value);
    else if (value === true) element.setAttribute(key, "");
    else element.setAttribute(key, String(value));
  }
  append(element, children);
  return element;
}

function append(parent, children) {
  for (const child of children) {
    if (child === null || child === undefined || child === false) continue;
    if (Array.isArray(child)) append(parent, child);
    else if (child instanceof Node) parent.appendChild(child);
    else parent.appendChild(document.createTextNode(String(child)));
  }
}

export function clear(element) {
  while (element.firstChild) element.removeChild(element.firstChild);
  return element;
}

export function replaceChildren(element, ...children) {
  clear(element);
  append(element, children);
  return element;
}

const TOAST_DURATION_MS = 4500;

export function toast(message, { error = false } = {}) {
  const container = document.getElementById("toasts");
  if (!container) return;
  const item = h(
    "div",
    { class: error ? "toast toast-error" : "toast", role: error ? "alert" : "status" },
    message,
  );
  container.appendChild(item);
  setTimeout(() => item.remove(), TOAST_DURATION_MS);
}

/** Trigger a browser download of text produced in the page. */
export function downloadText(filename, text, type = "text/csv") {
  const blob = new Blob([text], { type: `${type};charset=utf-8` });
  const url = URL.createObjectURL(blob);
  const link = h("a", { href: url, download: filename });
  document.body.appendChild(link);
  link.click();
  link.remove();
  setTimeout(() => URL.revokeObjectURL(url), 1000);
}

export function debounce(fn, delayMs) {
  let timer = null;
  return (...args) => {
    clearTimeout(timer);
    timer = setTimeout(() => fn(...args), delayMs);
  };
}

/** The attributes of a table's sideways-scrolling wrapper: a labelled region keyboard users can
 * focus and scroll (axe: scrollable-region-focusable). */
export function scrollRegion(label) {
  return { class: "table-wrap", tabindex: "0", role: "region", "aria-label": label };
}
