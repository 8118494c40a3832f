// Loads the scene of a robot_safety replay page into meshcat's viewer, then keeps the readout
// (time, and per arm the true force and margin) in step with the animation.
//
// REPLAY_STEPS holds, in order, ["cmd", base64 msgpack] (a meshcat command), ["gz", base64
// gzip msgpack] (a large one, inflated by fflate) or ["clone", src, dst] (a mesh already loaded,
// reused). The outcome is written as JSON into #replay-status for tests and tools.
(function () {
  "use strict";
  var status = document.getElementById("replay-status");

  function decode(b64) {
    var s = atob(b64), u = new Uint8Array(s.length);
    for (var i = 0; i < s.length; i++) u[i] = s.charCodeAt(i);
    return u;
  }
  function split(p) { return p.split("/").filter(function (x) { return x.length > 0; }); }

  function sample(times, t) {  // the last frame at or before t
    var lo = 0, hi = times.length - 1;
    if (t <= times[0]) return 0;
    while (lo < hi) {
      var mid = (lo + hi + 1) >> 1;
      if (times[mid] <= t) lo = mid; else hi = mid - 1;
    }
    return lo;
  }
  function signed(x) { return (x >= 0 ? "+" : "\u2212") + Math.abs(x).toFixed(2); }
  function escapeHtml(s) {
    return String(s).replace(/[&<>"']/g, function (c) {
      return {"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}[c];
    });
  }

  function drawReadout(box, t) {
    var R = REPLAY_READOUT;
    var rows = ["<tr><td class=n colspan=6><b>t = " + t.toFixed(2) + " s</b></td></tr>"];
    R.arms.forEach(function (a) {
      var i = sample(a.t, t), f = a.f[i], m = a.m[i];
      var s = Math.abs(f) <= R.contact_eps ? -1 : (m < 0 ? 2 : (m <= R.near ? 1 : 0));
      var swatch = s < 0 ? "#d1d5db" : R.colors[s];
      rows.push("<tr><td class=n><b class=c style='background:" + swatch + "'></b> " +
        escapeHtml(a.name) + "</td><td>f<sub>c</sub> " + signed(f) + " N</td><td>margin " +
        signed(m) + " N</td><td>" + (s < 0 ? "no contact" : "now " + R.states[s]) + "</td><td>min " +
        signed(a.min_margin) + " N</td><td>" + a.below + " steps past limit</td></tr>");
    });
    box.innerHTML = "<table>" + rows.join("") + "</table>";
  }

  function startReadout(anim) {
    var box = document.getElementById("replay-readout"), last = null;
    function frame() {
      var t = Math.max(0, Number(anim.time) || 0);
      if (t !== last) { last = t; drawReadout(box, t); }
      requestAnimationFrame(frame);
    }
    var t0 = Math.max(0, Number(anim.time) || 0);
    drawReadout(box, t0);
    last = t0;
    requestAnimationFrame(frame);
  }

  try {
    var nCmd = 0, nClone = 0;
    for (var k = 0; k < REPLAY_STEPS.length; k++) {
      var step = REPLAY_STEPS[k];
      if (step[0] === "cmd") {
        viewer.handle_command_bytearray(decode(step[1])); nCmd++;
      } else if (step[0] === "gz") {
        viewer.handle_command_bytearray(fflate.gunzipSync(decode(step[1]))); nCmd++;
      } else if (step[0] === "clone") {
        var src = viewer.scene_tree.find(split(step[1]).concat(["<object>"])).object;
        viewer.set_object(split(step[2]), src.clone()); nClone++;
      }
      REPLAY_STEPS[k] = null;
    }
    var anim = viewer.animator, frames = 0, tracks = 0;
    anim.actions.forEach(function (a) {
      a.getClip().tracks.forEach(function (tr) {
        tracks++; frames = Math.max(frames, tr.times.length);
      });
    });
    var m = /(?:^#|&)t=([0-9.eE+-]+)/.exec(window.location.hash);
    if (m) {
      var t = parseFloat(m[1]);
      anim.pause(); anim.seek(t); anim.display_progress(t);
    }
    startReadout(anim);
    status.textContent = JSON.stringify({ok: true, commands: nCmd, clones: nClone,
      actions: anim.actions.length, tracks: tracks, frames: frames, duration: anim.duration,
      load_ms: Math.round(performance.now()),
      readout: document.getElementById("replay-readout").textContent});
  } catch (e) {
    status.textContent = JSON.stringify({ok: false, error: String((e && e.stack) || e)});
    document.getElementById("replay-readout").textContent =
      "replay failed to load: " + String((e && e.message) || e);
  }
})();
