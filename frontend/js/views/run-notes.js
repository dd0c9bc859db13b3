// The run page's "Notes" card: what the run showed, in the user's words, and the in-place edit
// of its name, tags and notes (PATCH /api/runs/{id}). Notes are Markdown text shown as written:
// they only ever reach the page as text (textContent, white-space: pre-wrap), never as HTML.
import { ApiError, endpoints } from "../api.js";
import { h, replaceChildren, toast } from "../dom.js";
import { parseTags, setFieldError } from "../fields.js";
import { LIMITS } from "../limits.js";

const NOTES_MAX_CHARS = LIMITS.notes_max_chars;
const NAME_MAX_CHARS = LIMITS.name_max_chars;

function field(id, label, input, help) {
  const error = h("span", {
    class: "field-error",
    id: `${id}-error`,
    hidden: true,
    "aria-live": "polite",
  });
  input.setAttribute("aria-describedby", `${id}-error`);
  return h(
    "div",
    { class: "field" },
    h("label", { for: id }, h("span", { class: "field-label" }, label)),
    input,
    help ? h("span", { class: "field-help" }, help) : null,
    error,
  );
}

/**
 * The card. `onSaved(run)` gets the updated run after a successful save. `render(run)` shows a
 * run's notes (called with every new version of the run; an open edit form is left alone).
 */
export function buildNotesCard(id, { onSaved }) {
  let run = null;
  let editing = false;

  const editButton = h(
    "button",
    {
      class: "btn btn-small",
      type: "button",
      id: "edit-notes",
      title: "Edit the run's name, tags and notes",
      onclick: startEditing,
    },
    "Edit",
  );
  const body = h("div", { class: "card-body" });
  const element = h(
    "div",
    { class: "card", id: "notes-card" },
    h("div", { class: "card-head" }, h("h2", {}, "Notes"), editButton),
    body,
  );

  const nameInput = h("input", {
    type: "text",
    id: "edit-name",
    maxlength: NAME_MAX_CHARS,
    spellcheck: "false",
  });
  const tagsInput = h("input", {
    type: "text",
    id: "edit-tags",
    placeholder: "comma separated",
    spellcheck: "false",
  });
  const notesInput = h("textarea", {
    id: "edit-notes-text",
    rows: "8",
    maxlength: NOTES_MAX_CHARS,
    placeholder: "What did this run show? (Markdown text)",
  });
  const counter = h("span", { class: "field-help", id: "notes-counter" });
  notesInput.addEventListener("input", updateCounter);
  notesInput.addEventListener("keydown", (event) => {
    if (event.key === "Enter" && (event.ctrlKey || event.metaKey)) {
      event.preventDefault();
      save();
    }
  });
  const fields = {
    name: field("edit-name", "Name", nameInput),
    tags: field("edit-tags", "Tags", tagsInput, "Comma separated; they replace the run's tags."),
    notes: field("edit-notes-text", "Notes", notesInput),
  };
  fields.notes.insertBefore(counter, fields.notes.querySelector(".field-error"));
  const saveButton = h(
    "button",
    { class: "btn btn-primary", type: "submit", id: "save-notes" },
    "Save",
  );
  const form = h(
    "form",
    {
      id: "notes-form",
      class: "notes-form",
      onsubmit: (event) => {
        event.preventDefault();
        save();
      },
    },
    fields.name,
    fields.tags,
    fields.notes,
    h(
      "div",
      { class: "notes-actions" },
      saveButton,
      h(
        "button",
        { class: "btn", type: "button", id: "cancel-notes", onclick: stopEditing },
        "Cancel",
      ),
    ),
  );

  function updateCounter() {
    const limit = NOTES_MAX_CHARS ? ` / ${NOTES_MAX_CHARS}` : "";
    counter.textContent = `${notesInput.value.length}${limit} characters · Ctrl+Enter saves`;
  }

  function readView() {
    const notes = run?.notes || "";
    return notes
      ? h("div", { class: "notes-text", id: "run-notes" }, notes)
      : h(
          "p",
          { class: "muted notes-empty", id: "run-notes-empty" },
          "No notes yet. Press Edit to write down what this run showed.",
        );
  }

  function render(updated) {
    run = updated;
    if (!editing) replaceChildren(body, readView());
  }

  function clearErrors() {
    for (const container of Object.values(fields)) setFieldError(container, null);
  }

  function startEditing() {
    if (!run) return;
    editing = true;
    editButton.hidden = true;
    nameInput.value = run.name || "";
    tagsInput.value = (run.tags || []).join(", ");
    notesInput.value = run.notes || "";
    updateCounter();
    clearErrors();
    replaceChildren(body, form);
    notesInput.focus();
  }

  function stopEditing() {
    editing = false;
    editButton.hidden = false;
    replaceChildren(body, readView());
  }

  // Only what changed is sent: a rename does not rewrite the notes, and the other way round.
  function changes() {
    const edit = {};
    const name = nameInput.value.trim();
    if (name !== (run.name || "")) edit.name = name;
    const tags = parseTags(tagsInput.value);
    if (JSON.stringify(tags) !== JSON.stringify(run.tags || [])) edit.tags = tags;
    if (notesInput.value !== (run.notes || "")) edit.notes = notesInput.value;
    return edit;
  }

  async function save() {
    const edit = changes();
    if (!Object.keys(edit).length) {
      stopEditing();
      return;
    }
    clearErrors();
    saveButton.disabled = true;
    try {
      const updated = await endpoints.updateRun(id, edit);
      run = updated;
      stopEditing();
      onSaved(updated);
      toast("Saved");
    } catch (error) {
      const fieldErrors = error instanceof ApiError ? error.fieldErrors : {};
      let shown = false;
      for (const [key, message] of Object.entries(fieldErrors)) {
        const name = key.split(".")[0];
        if (fields[name]) {
          setFieldError(fields[name], message);
          shown = true;
        }
      }
      if (!shown) toast(error.message, { error: true });
    } finally {
      saveButton.disabled = false;
    }
  }

  return { element, render };
}
