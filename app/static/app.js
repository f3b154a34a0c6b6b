// Fetchwise: the project's own small script.  The pages work without it;
// it adds live planning progress (server-sent events, polling when they are
// not available) and keyboard shortcuts.
(function () {
  "use strict";
  var csrf = (document.querySelector('meta[name="csrf-token"]') || {}).content || "";

  function fmtCost(x) { return x === null || x === undefined ? "–" : Number(x).toLocaleString("en-US", {minimumFractionDigits: 1, maximumFractionDigits: 1}); }
  function fmtPct(x) { return x === null || x === undefined ? "–" : (100 * x).toFixed(1) + " %"; }

  function showJob(box, job) {
    var p = job.progress || {};
    var set = function (name, text) {
      var el = box.querySelector('[data-field="' + name + '"]');
      if (el) { el.textContent = text; }
    };
    set("status", job.status);
    set("phase", p.phase || (job.status === "queued" ? "waiting for a worker" : "starting"));
    set("nodes", p.nodes ? Number(p.nodes).toLocaleString("en-US") : "0");
    set("incumbent", fmtCost(p.incumbent_cost));
    set("gap", fmtPct(p.gap));
    set("elapsed", p.elapsed_s ? p.elapsed_s.toFixed(1) + " s" : "–");
    set("tasks", p.tasks_total ? p.tasks_done + " of " + p.tasks_total : "–");
    box.setAttribute("data-status", job.status);
    box.setAttribute("data-phase", p.phase || "");
    // the revision's row in the table below says the same (queued, then running)
    document.querySelectorAll('[data-job-badge="' + job.id + '"]').forEach(function (el) {
      el.textContent = job.status;
      el.className = "badge st-" + job.status;
    });
    var bar = box.querySelector('[data-field="bar"]');
    if (!bar) { return; }
    if (p.tasks_total) { bar.value = p.tasks_done / p.tasks_total; }          // re-solves
    else if (p.gap !== null && p.gap !== undefined) { bar.value = Math.max(0, 1 - p.gap); }
  }

  function finished(job) {
    return job.status === "succeeded" || job.status === "failed" || job.status === "cancelled";
  }

  function reloadSoon() { window.setTimeout(function () { window.location.reload(); }, 150); }

  function poll(box, id) {
    var timer = window.setInterval(function () {
      fetch("/api/v1/jobs/" + id, {credentials: "same-origin", headers: {"Accept": "application/json"}})
        .then(function (r) { return r.ok ? r.json() : null; })
        .then(function (job) {
          if (!job) { return; }
          showJob(box, job);
          if (finished(job)) { window.clearInterval(timer); reloadSoon(); }
        })
        .catch(function () { /* the next poll tries again */ });
    }, 500);
  }

  function follow(box) {
    var id = box.getAttribute("data-job");
    if (!id) { return; }
    if (!window.EventSource) { poll(box, id); return; }
    var es = new EventSource("/api/v1/jobs/" + id + "/events");
    var got = false;
    es.addEventListener("progress", function (e) { got = true; showJob(box, JSON.parse(e.data)); });
    es.addEventListener("done", function (e) { es.close(); showJob(box, JSON.parse(e.data)); reloadSoon(); });
    es.onerror = function () {
      // the stream ended or cannot be opened (a proxy that buffers): poll instead
      es.close();
      poll(box, id);
    };
  }

  document.querySelectorAll('[data-testid="job-progress"][data-job]').forEach(follow);

  // keyboard: 1-9 show that plan; "i" jumps to the inputs
  document.addEventListener("keydown", function (e) {
    var t = e.target;
    if (e.altKey || e.ctrlKey || e.metaKey || (t && (t.tagName === "INPUT" || t.tagName === "TEXTAREA" || t.tagName === "SELECT"))) { return; }
    if (/^[1-9]$/.test(e.key)) {
      var link = document.querySelector('.tabs a[data-key="' + e.key + '"]');
      if (link) { window.location.href = link.href; }
    } else if (e.key === "i") {
      var form = document.getElementById("inputs");
      if (form) { form.scrollIntoView(); var first = form.querySelector("input:not([type=hidden])"); if (first) { first.focus(); } }
    }
  });

  // confirm before approving: the approval goes to the robot and the MES
  document.querySelectorAll('[data-testid="approve"]').forEach(function (b) {
    b.form.addEventListener("submit", function (e) {
      if (!window.confirm("Approve Plan " + b.getAttribute("data-choice") + "? The robot and the MES receive it; the session then takes no more changes.")) { e.preventDefault(); }
    });
  });
  window.fetchwiseCsrf = csrf;
}());
