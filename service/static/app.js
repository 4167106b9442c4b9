/* wetdem pages: keep states and progress live by polling the JSON API.
 *
 * The page says what it shows in <body data-page="index|sweep|job" data-id data-state>.
 * Every value is written with textContent, never as HTML. A job or sweep page that was
 * rendered before its job/sweep finished reloads once when it has, to show the results.
 */
(function () {
  "use strict";

  var POLL_MS = 2000;
  var RELOAD_AFTER_MS = 15000;   // a running sweep page reloads for new results at most this often
  var TERMINAL = { succeeded: true, failed: true, cancelled: true };
  var STATES = ["succeeded", "running", "queued", "failed", "cancelled"];

  var body = document.body;
  var kind = body.getAttribute("data-page") || "";
  var live = document.getElementById("live");

  function AuthLost() {}

  function setLive(text, bad) {
    if (!live) return;
    live.textContent = text;
    live.className = bad ? "live bad" : "live";
  }

  function signedOut() {
    if (!live) return;
    live.textContent = "";
    live.className = "live bad";
    var a = document.createElement("a");
    a.href = "/login?next=" + encodeURIComponent(location.pathname);
    a.textContent = "signed out: sign in again";
    live.appendChild(a);
  }

  function getJSON(url) {
    return fetch(url, {
      credentials: "same-origin",
      cache: "no-store",
      headers: { Accept: "application/json" }
    }).then(function (r) {
      if (r.status === 401) throw new AuthLost();
      if (!r.ok) throw new Error(url + ": HTTP " + r.status);
      return r.json();
    });
  }

  // ------------------------------------------------------------ formatting

  function pct(p) {
    var v = Math.max(0, Math.min(1, Number(p) || 0)) * 100;
    return v;
  }

  function countsText(counts, n) {
    var s = n + " job" + (n === 1 ? "" : "s");
    STATES.forEach(function (k) {
      if (counts && counts[k]) s += " · " + counts[k] + " " + k;
    });
    return s;
  }

  function isoText(iso) {
    if (!iso) return "—";
    return String(iso).slice(0, 19).replace("T", " ") + " UTC";
  }

  function duration(s) {
    if (s === null || s === undefined || !isFinite(s)) return "";
    s = Math.round(s);
    if (s < 60) return s + " s";
    if (s < 3600) return Math.floor(s / 60) + " min " + String(s % 60).padStart(2, "0") + " s";
    return Math.floor(s / 3600) + " h " + String(Math.floor((s % 3600) / 60)).padStart(2, "0") +
      " min";
  }

  function clock() {
    var d = new Date();
    return [d.getHours(), d.getMinutes(), d.getSeconds()].map(function (x) {
      return String(x).padStart(2, "0");
    }).join(":");
  }

  // ------------------------------------------------------------ filling elements

  function field(root, name) {
    return root.querySelector('[data-f="' + name + '"]');
  }

  function setText(el, text) {
    if (el && el.textContent !== text) el.textContent = text;
  }

  function setState(root, state) {
    var b = field(root, "state");
    if (!b) return;
    setText(b, state);
    b.className = "badge s-" + state;
  }

  function setProgress(root, progress, state) {
    var box = field(root, "progress");
    if (!box) return;
    var v = pct(progress);
    var barEl = box.querySelector(".bar");
    var fill = box.querySelector(".bar span");
    if (barEl) {
      barEl.className = "bar s-" + state;
      barEl.setAttribute("aria-valuenow", v.toFixed(0));
    }
    if (fill) fill.style.width = v.toFixed(1) + "%";
    setText(field(box, "pct"), v.toFixed(0) + "%");
  }

  function fillSweepRow(tr, s) {
    var a = field(tr, "name");
    if (a) {
      a.href = "/sweeps/" + encodeURIComponent(s.id);
      setText(a, s.name);
    }
    setText(field(tr, "id"), s.id);
    setState(tr, s.state);
    setProgress(tr, s.progress, s.state);
    setText(field(tr, "counts"), countsText(s.counts, s.n_jobs));
    var c = field(tr, "created");
    if (c && !c.textContent.trim()) setText(c, isoText(s.created_at));
  }

  function fillJobRow(tr, j, sweepNames) {
    var a = field(tr, "link");
    if (a) {
      a.href = "/jobs/" + encodeURIComponent(j.id);
      var code = a.querySelector("code") || a;
      setText(code, j.id);
    }
    setState(tr, j.state);
    setProgress(tr, j.progress, j.state);
    var ph = field(tr, "phase");
    if (ph) {
      setText(ph, j.phase || "");
      ph.title = j.message || "";
    }
    var sw = field(tr, "sweep");
    if (sw) {
      if (j.sweep_id) {
        sw.hidden = false;
        sw.href = "/sweeps/" + encodeURIComponent(j.sweep_id);
        setText(sw, sweepNames[j.sweep_id] || j.sweep_id);
      } else {
        sw.hidden = true;
      }
    }
    var c = field(tr, "created");
    if (c && !c.textContent.trim()) setText(c, isoText(j.created_at));
  }

  /* Make the rows of table #id match `items` (newest first), creating missing rows from
   * <template id="tpl-ID"> and removing those that are gone. */
  function syncTable(id, items, fill) {
    var tableEl = document.getElementById(id);
    var tpl = document.getElementById("tpl-" + id);
    if (!tableEl || !tableEl.tBodies.length) return;
    var tbody = tableEl.tBodies[0];
    var existing = new Map();
    var emptyRow = null;
    Array.prototype.forEach.call(tbody.rows, function (tr) {
      if (tr.hasAttribute("data-empty")) emptyRow = tr;
      else if (tr.getAttribute("data-id")) existing.set(tr.getAttribute("data-id"), tr);
    });
    var prev = null;
    items.forEach(function (item) {
      var tr = existing.get(item.id);
      if (tr) {
        existing.delete(item.id);
      } else {
        if (!tpl || !tpl.content.firstElementChild) return;
        tr = tpl.content.firstElementChild.cloneNode(true);
        tr.setAttribute("data-id", item.id);
        var c = field(tr, "created");
        if (c) c.textContent = "";
      }
      fill(tr, item);
      var ref = prev ? prev.nextElementSibling : tbody.firstElementChild;
      if (ref !== tr) tbody.insertBefore(tr, ref);
      prev = tr;
    });
    existing.forEach(function (tr) { tr.remove(); });
    if (emptyRow) emptyRow.hidden = items.length > 0;
  }

  // ------------------------------------------------------------ the pages

  function pollIndex() {
    return Promise.all([getJSON("/v1/sweeps"), getJSON("/v1/jobs?limit=50")])
      .then(function (res) {
        var sweeps = res[0], jobs = res[1], names = {};
        sweeps.forEach(function (s) { names[s.id] = s.name; });
        syncTable("sweeps", sweeps, fillSweepRow);
        syncTable("jobs", jobs, function (tr, j) { fillJobRow(tr, j, names); });
        return true;
      });
  }

  function pollSweep() {
    var id = body.getAttribute("data-id");
    var renderedDone = Number(body.getAttribute("data-done")) || 0;
    var q = encodeURIComponent(id);
    return Promise.all([getJSON("/v1/sweeps/" + q), getJSON("/v1/jobs?sweep=" + q + "&limit=100000")])
      .then(function (res) {
        var s = res[0], jobs = res[1];
        var status = document.getElementById("status");
        setState(document.querySelector(".title"), s.state);
        if (status) {
          setProgress(status, s.progress, s.state);
          setText(field(status, "counts"), countsText(s.counts, s.n_jobs));
          var eta = duration(s.eta_seconds);
          setText(field(status, "eta"), eta ? "about " + eta + " left" : "");
        }
        jobs.forEach(function (j) {
          var tr = document.querySelector('tr[data-job="' + CSS.escape(j.id) + '"]');
          if (!tr) return;
          setState(tr, j.state);
          setText(field(tr, "pct"), j.state === "running" ? pct(j.progress).toFixed(0) + "%" : "");
        });
        var done = 0;
        ["succeeded", "failed", "cancelled"].forEach(function (k) { done += s.counts[k] || 0; });
        if (done > renderedDone &&
            (TERMINAL[s.state] || performance.now() > RELOAD_AFTER_MS)) {
          location.reload();
          return false;
        }
        return !TERMINAL[s.state];
      });
  }

  function pollJob() {
    var id = body.getAttribute("data-id");
    var rendered = body.getAttribute("data-state");
    return getJSON("/v1/jobs/" + encodeURIComponent(id)).then(function (j) {
      var status = document.getElementById("status");
      setState(document.querySelector(".title"), j.state);
      if (status) {
        setProgress(status, j.progress, j.state);
        setText(field(status, "phase"), j.phase || "");
        var msg = (j.message || "").replace(/ \u00b7 about \d+ s left$/, "");
        setText(field(status, "message"), msg && msg !== j.phase ? msg : "");
        if (j.started_at) setText(field(status, "started"), isoText(j.started_at));
        var eta = duration(j.eta_seconds);
        setText(field(status, "eta"), eta ? "about " + eta + " left" : "");
        setText(field(status, "attempts"), j.attempts + " of " + j.max_attempts);
        var err = field(status, "error");
        if (err) {
          err.hidden = !j.error;
          setText(err, j.error || "");
        }
      }
      if (TERMINAL[j.state]) {
        if (!TERMINAL[rendered]) location.reload();
        return false;
      }
      return true;
    });
  }

  var pollers = { index: pollIndex, sweep: pollSweep, job: pollJob };
  var poll = pollers[kind];
  if (!poll) return;
  var initial = body.getAttribute("data-state");
  if (kind !== "index" && TERMINAL[initial]) return;   // finished: nothing changes any more

  var timer = null;
  var stopped = false;

  function schedule(ms) {
    if (stopped) return;
    clearTimeout(timer);
    timer = setTimeout(tick, ms);
  }

  function tick() {
    if (document.hidden) return;       // resumes on visibilitychange
    var p;
    try {
      p = poll();
    } catch (e) {
      setLive("live updates stopped", true);
      return;
    }
    p.then(function (again) {
      setLive("live · " + clock());
      if (again) schedule(POLL_MS);
      else stopped = true;
    }, function (e) {
      if (e instanceof AuthLost) {
        stopped = true;
        signedOut();
        return;
      }
      setLive("cannot reach the service; retrying", true);
      schedule(POLL_MS * 2);
    });
  }

  document.addEventListener("visibilitychange", function () {
    if (!document.hidden) schedule(0);
  });
  setLive("live");
  schedule(POLL_MS);
})();
