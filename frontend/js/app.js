// Boot: the router picks a view, the settings dialog keeps the API token, and the banner
// reports when the server went away (then retries until it is back and re-renders).
import { checkHealth, getToken, onConnectivityChange, serverInfo, setToken } from "./api.js";
import { h, replaceChildren } from "./dom.js";
import { purgePlots } from "./plots.js";
import { currentRoute } from "./router.js";
import * as compareView from "./views/compare.js";
import * as newRunView from "./views/new-run.js";
import * as runDetailView from "./views/run-detail.js";
import * as runsView from "./views/runs.js";
import * as studiesView from "./views/studies.js";
import * as studyView from "./views/study.js";

const RETRY_INITIAL_S = 2;
const RETRY_MAX_S = 30;

const viewRoot = document.getElementById("view");
let unmountCurrent = null;

function resolve(route) {
  const [first, second] = route.segments;
  if (!first || first === "runs") {
    if (second === undefined) return { view: runsView, nav: "runs", args: {} };
    if (/^\d+$/.test(second))
      return { view: runDetailView, nav: "runs", args: { id: Number(second) } };
  }
  if (first === "new" && second === undefined) return { view: newRunView, nav: "new", args: {} };
  if (first === "compare" && second === undefined)
    return { view: compareView, nav: "compare", args: {} };
  if (first === "studies") {
    if (second === undefined) return { view: studiesView, nav: "studies", args: {} };
    if (/^\d+$/.test(second))
      return { view: studyView, nav: "studies", args: { id: Number(second) } };
  }
  return null;
}

function renderNotFound(path) {
  replaceChildren(
    viewRoot,
    h(
      "div",
      { class: "card" },
      h(
        "div",
        { class: "empty" },
        h("h2", {}, "Page not found"),
        h("p", {}, `Nothing lives at #${path}.`),
        h("a", { class: "btn btn-primary", href: "#/runs" }, "Go to runs"),
      ),
    ),
  );
}

function render() {
  if (unmountCurrent) {
    try {
      unmountCurrent();
    } catch (error) {
      console.error(error);
    }
    unmountCurrent = null;
  }
  purgePlots(viewRoot);
  replaceChildren(viewRoot);
  const route = currentRoute();
  const resolved = resolve(route);
  for (const link of document.querySelectorAll("[data-nav]")) {
    link.classList.toggle("active", Boolean(resolved) && link.dataset.nav === resolved.nav);
  }
  if (!resolved) {
    renderNotFound(route.path);
    return;
  }
  const cleanup = resolved.view.mount(viewRoot, { params: route.params, ...resolved.args });
  unmountCurrent = typeof cleanup === "function" ? cleanup : null;
}

// --- server-gone banner ------------------------------------------------------------------

const banner = document.getElementById("server-banner");
const bannerText = document.getElementById("server-banner-text");
let retryTimer = null;
let countdownTimer = null;
let retryDelayS = RETRY_INITIAL_S;

function scheduleRetry() {
  clearTimeout(retryTimer);
  clearInterval(countdownTimer);
  let remaining = retryDelayS;
  bannerText.textContent = `Cannot reach the server. Retrying in ${remaining} s…`;
  countdownTimer = setInterval(() => {
    remaining -= 1;
    if (remaining > 0)
      bannerText.textContent = `Cannot reach the server. Retrying in ${remaining} s…`;
  }, 1000);
  retryTimer = setTimeout(retryNow, retryDelayS * 1000);
  retryDelayS = Math.min(RETRY_MAX_S, retryDelayS * 2);
}

async function retryNow() {
  clearTimeout(retryTimer);
  clearInterval(countdownTimer);
  bannerText.textContent = "Cannot reach the server. Retrying…";
  const ok = await checkHealth();
  if (!ok) scheduleRetry();
}

onConnectivityChange((reachable) => {
  if (reachable) {
    banner.hidden = true;
    clearTimeout(retryTimer);
    clearInterval(countdownTimer);
    retryDelayS = RETRY_INITIAL_S;
    render(); // whatever failed while the server was gone is fetched again
  } else {
    banner.hidden = false;
    scheduleRetry();
  }
});

document.getElementById("server-retry").addEventListener("click", retryNow);

// --- settings dialog (API token) ---------------------------------------------------------

const dialog = document.getElementById("settings-dialog");
const tokenInput = document.getElementById("settings-token");
const tokenIndicator = document.getElementById("token-indicator");

let authRequired = false; // from /healthz: the server was started with EMPC_API_TOKEN

function refreshTokenIndicator() {
  const hasToken = Boolean(getToken());
  tokenIndicator.hidden = !hasToken && !authRequired;
  tokenIndicator.textContent = hasToken ? "token set" : "token required";
  tokenIndicator.classList.toggle("token-missing", !hasToken);
  tokenIndicator.title = hasToken
    ? "An API token is stored in this browser"
    : "This server requires an API token for changes: open Settings";
}

async function readServerInfo() {
  try {
    const info = await serverInfo();
    authRequired = Boolean(info?.auth_required);
  } catch {
    authRequired = false; // unknown: the banner deals with an unreachable server
  }
  refreshTokenIndicator();
}

document.getElementById("settings-button").addEventListener("click", () => {
  tokenInput.value = getToken();
  dialog.showModal();
  tokenInput.focus();
});
document.getElementById("settings-cancel").addEventListener("click", () => dialog.close());
document.getElementById("settings-clear").addEventListener("click", () => {
  tokenInput.value = "";
});
document.getElementById("settings-form").addEventListener("submit", () => {
  setToken(tokenInput.value.trim());
  refreshTokenIndicator();
});

refreshTokenIndicator();
readServerInfo();
tokenIndicator.addEventListener("click", () => document.getElementById("settings-button").click());
window.addEventListener("hashchange", render);
if (!window.location.hash) history.replaceState(null, "", "#/runs");
render();
