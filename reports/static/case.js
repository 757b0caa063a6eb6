// renderconf case page: flip, zoom (crisp), the values under the cursor. No network.
(function () {
  "use strict";

  function bytes(b64) {
    var bin = atob(b64);
    var out = new Uint8Array(bin.length);
    for (var i = 0; i < bin.length; i++) { out[i] = bin.charCodeAt(i); }
    return out;
  }
  // The page's arrays (reports/images.py packed): zlib-compressed, byte-shuffled
  // little-endian float32 or uint8, each stored once and shared by the sections.
  var storeEl = document.getElementById("page-arrays");
  var store = storeEl ? JSON.parse(storeEl.textContent) : {};
  var loaded = {};
  function inflate(b64) {
    if (typeof DecompressionStream === "undefined") {
      return Promise.reject(new Error("this browser has no DecompressionStream"));
    }
    var stream = new Blob([bytes(b64)]).stream().pipeThrough(new DecompressionStream("deflate"));
    return new Response(stream).arrayBuffer().then(function (b) { return new Uint8Array(b); });
  }
  function unshuffle(u8, size) {
    var n = u8.length / size;
    var out = new Uint8Array(u8.length);
    for (var b = 0; b < size; b++) {
      for (var i = 0; i < n; i++) { out[i * size + b] = u8[b * n + i]; }
    }
    return out;
  }
  function load(key) {
    if (!loaded[key]) {
      var entry = store[key];
      if (!entry) { return Promise.reject(new Error("no array " + key)); }
      var size = entry.kind === "f32" ? 4 : 1;
      loaded[key] = inflate(entry.z).then(function (u8) {
        var raw = unshuffle(u8, size);
        var values = size === 4 ? new Float32Array(raw.buffer) : raw;
        return { values: values, channels: entry.channels, kind: entry.kind };
      });
    }
    return loaded[key];
  }
  function num(v) {
    if (Number.isNaN(v)) { return "NaN"; }
    if (!Number.isFinite(v)) { return v > 0 ? "+Inf" : "-Inf"; }
    return v.toFixed(6);
  }
  function short(v) {
    return Number.isFinite(v) ? String(parseFloat(v.toPrecision(4))) : num(v);
  }
  function pixel(arr, i) {
    var out = [];
    for (var c = 0; c < arr.channels; c++) { out.push(arr.values[i * arr.channels + c]); }
    return out;
  }
  function row(values) { return values.map(num).join("  "); }

  // each image is on the page once: the others of the same key take its source
  document.querySelectorAll("img[data-image]:not([src])").forEach(function (im) {
    var key = im.getAttribute("data-image");
    var from = document.querySelector('img[data-image="' + key + '"][src]');
    if (from) { im.setAttribute("src", from.getAttribute("src")); }
  });

  var sections = [];
  function scaleOf(im) { return im ? Number(im.getAttribute("data-scale") || 1) : 1; }

  function setup(sec) {
    var script = sec.querySelector("script.section-data");
    if (!script) { return; }
    var data = JSON.parse(script.textContent);
    if (!data) { return; }
    var W = data.w, H = data.h, zooms = data.zooms;
    var arrays = {};
    var ready = false;
    var last = null;  // the pixel last shown, shown again once the arrays are in
    var imgs = Array.prototype.slice.call(sec.querySelectorAll("img.px"));
    var boxes = Array.prototype.slice.call(sec.querySelectorAll(".box"));
    var label = sec.querySelector(".zoom-label");
    var flipImg = sec.querySelector("img.flip");
    var flipLabel = sec.querySelector(".flip-label");
    var refImg = sec.querySelector('.panels img[data-key="reference"]');
    var tgtImg = sec.querySelector('.panels img[data-key="target"]');
    var cell = function (name) { return sec.querySelector(".ro-" + name); };
    var zoom = data.zoom;
    var pinned = null;
    var eightBit = null;  // {reference: Uint8ClampedArray, target: ...} when floats are not embedded

    function applyZoom() {
      imgs.forEach(function (im) {
        var k = zoom * scaleOf(im);
        im.style.width = (Number(im.getAttribute("data-w")) * k) + "px";
        im.style.height = (Number(im.getAttribute("data-h")) * k) + "px";
      });
      label.textContent = zoom + "×";
      sec.setAttribute("data-zoom", String(zoom));
      if (pinned) { mark(pinned[0], pinned[1]); }
    }
    function step(dir, anchor) {
      var i = zooms.indexOf(zoom);
      if (i < 0) { i = 0; }
      var j = Math.max(0, Math.min(zooms.length - 1, i + dir));
      if (j === i) { return; }
      var old = zoom;
      zoom = zooms[j];
      applyZoom();
      if (anchor) {  // keep the image pixel under the cursor where it was
        var box = anchor.box;
        box.scrollLeft = anchor.x / old * zoom - anchor.cx;
        box.scrollTop = anchor.y / old * zoom - anchor.cy;
        sync(box);
      }
      if (pinned) { mark(pinned[0], pinned[1]); }
    }
    sec.querySelector(".zoom-in").addEventListener("click", function () { step(1); });
    sec.querySelector(".zoom-out").addEventListener("click", function () { step(-1); });
    sec.querySelector(".zoom-reset").addEventListener("click", function () {
      zoom = data.zoom; applyZoom();
    });

    // scroll positions are kept in image pixels, so boxes of different scales agree
    var syncing = false;
    function sync(from) {
      if (syncing) { return; }
      syncing = true;
      var k = scaleOf(from.querySelector("img.px"));
      boxes.forEach(function (b) {
        if (b === from) { return; }
        var r = scaleOf(b.querySelector("img.px")) / k;
        b.scrollLeft = from.scrollLeft * r;
        b.scrollTop = from.scrollTop * r;
      });
      syncing = false;
    }
    boxes.forEach(function (box) {
      box.addEventListener("scroll", function () { sync(box); });
      box.addEventListener("wheel", function (e) {
        e.preventDefault();
        var r = box.getBoundingClientRect();
        var cx = e.clientX - r.left, cy = e.clientY - r.top;
        step(e.deltaY < 0 ? 1 : -1,
             { box: box, cx: cx, cy: cy, x: cx + box.scrollLeft, y: cy + box.scrollTop });
      }, { passive: false });
    });

    function flip() {
      if (!flipImg || !refImg || !tgtImg) { return; }
      var toTarget = flipImg.getAttribute("data-showing") === "reference";
      flipImg.src = toTarget ? tgtImg.src : refImg.src;
      flipImg.setAttribute("data-showing", toTarget ? "target" : "reference");
      flipImg.alt = toTarget ? "target" : "reference";
      if (flipLabel) { flipLabel.textContent = "Showing: " + (toTarget ? "target" : "reference"); }
    }
    var btn = sec.querySelector(".flip-btn");
    if (btn) { btn.addEventListener("click", flip); }

    function mark(x, y) {
      boxes.forEach(function (box) {
        var m = box.querySelector(".marker"), im = box.querySelector("img.px");
        if (!m || !im) { return; }
        var k = zoom * scaleOf(im);
        m.style.display = "block";
        m.style.left = (x * k) + "px";
        m.style.top = (y * k) + "px";
        m.style.width = Math.max(k, 2) + "px";
        m.style.height = Math.max(k, 2) + "px";
      });
    }

    function read8(img) {
      var c = document.createElement("canvas");
      c.width = W; c.height = H;
      var g = c.getContext("2d");
      g.drawImage(img, 0, 0, W, H);
      return g.getImageData(0, 0, W, H).data;
    }
    function eight(name, img, i) {
      if (!img) { return null; }
      if (!eightBit) { eightBit = {}; }
      if (!eightBit[name]) {
        try { eightBit[name] = read8(img); } catch (err) { eightBit[name] = "unavailable"; }
      }
      var d = eightBit[name];
      if (d === "unavailable") { return "unavailable"; }
      var out = [];
      for (var c = 0; c < 3; c++) {
        var k = d[i * 4 + c];
        out.push(k + "/255 (" + (k / 255).toFixed(4) + ")");
      }
      return out.join("  ");
    }

    function show(x, y) {
      var i = y * W + x;
      last = [x, y];
      cell("pixel").textContent = "x " + x + ", y " + y + (ready ? "" : " (loading values…)");
      var ref = arrays.reference, tgt = arrays.target;
      if (ref) {
        cell("reference").textContent = row(pixel(ref, i));
      } else if (!data.floats) {
        cell("reference").textContent = eight("reference", refImg, i) || "—";
      } else {
        cell("reference").textContent = "—";
      }
      if (cell("target")) {
        if (tgt) {
          cell("target").textContent = row(pixel(tgt, i));
        } else if (!data.floats) {
          cell("target").textContent = eight("target", tgtImg, i) || "—";
        } else {
          cell("target").textContent = "—";
        }
      }
      if (cell("delta")) {
        if (ref && tgt) {
          var a = pixel(ref, i), b = pixel(tgt, i);
          cell("delta").textContent = b.map(function (v, c) {
            var d = v - a[c];
            return (d >= 0 ? "+" : "") + num(d);
          }).join(" ");
        } else { cell("delta").textContent = "—"; }
      }
      cell("lo").textContent = arrays.lo ? row(pixel(arrays.lo, i)) : "—";
      cell("hi").textContent = arrays.hi ? row(pixel(arrays.hi, i)) : "—";
      ["deltae", "ssim", "flip"].forEach(function (k) {
        cell(k).textContent = arrays[k] ? short(arrays[k].values[i]) : "—";
      });
      cell("coverage").textContent = arrays.coverage
        ? (data.coverage_names[String(arrays.coverage.values[i])] || "?") : "—";
      var errs = [];
      if (arrays.coverage_errors) {
        errs.push(data.error_names[String(arrays.coverage_errors.values[i])] || "?");
      }
      if (arrays.value_classes) {
        errs.push("value " + (data.value_names[String(arrays.value_classes.values[i])] || "?"));
      }
      cell("errors").textContent = errs.length ? errs.join("; ") : "—";
      mark(x, y);
    }

    function at(e, im) {
      var w = Number(im.getAttribute("data-w")), h = Number(im.getAttribute("data-h"));
      var r = im.getBoundingClientRect();
      var x = Math.floor((e.clientX - r.left) * w / r.width);
      var y = Math.floor((e.clientY - r.top) * h / r.height);
      return [Math.max(0, Math.min(W - 1, x)), Math.max(0, Math.min(H - 1, y))];
    }
    imgs.forEach(function (im) {
      im.addEventListener("mousemove", function (e) {
        if (pinned) { return; }
        var p = at(e, im); show(p[0], p[1]);
      });
      im.addEventListener("click", function (e) {
        var p = at(e, im);
        if (pinned && pinned[0] === p[0] && pinned[1] === p[1]) {
          pinned = null;
        } else {
          pinned = p; show(p[0], p[1]);
        }
        sec.setAttribute("data-pinned", pinned ? "yes" : "no");
      });
    });
    applyZoom();
    sections.push({ flip: flip });
    var names = Object.keys(data.arrays);
    Promise.all(names.map(function (k) { return load(data.arrays[k]); })).then(function (list) {
      names.forEach(function (k, n) { arrays[k] = list[n]; });
      ready = true;
      sec.setAttribute("data-ready", "yes");
      if (last) { show(last[0], last[1]); }
    }, function (err) {
      sec.setAttribute("data-ready", "unavailable");
      var note = sec.querySelector(".ro-note");
      if (note) { note.textContent = "The values under the cursor are unavailable: " + err.message; }
    });
  }

  document.querySelectorAll("section.target").forEach(setup);
  document.addEventListener("keydown", function (e) {
    var t = e.target;
    if (t && (t.tagName === "INPUT" || t.tagName === "TEXTAREA" || t.isContentEditable)) { return; }
    if ((e.key === "f" || e.key === "F") && !e.ctrlKey && !e.metaKey && !e.altKey) {
      sections.forEach(function (s) { s.flip(); });
    }
  });
})();
