// renderconf report index: filter the case × target matrix by text, stage and verdict.
(function () {
  "use strict";
  var text = document.getElementById("filter-text");
  var stage = document.getElementById("filter-stage");
  var verdict = document.getElementById("filter-verdict");
  var shown = document.getElementById("shown-count");
  var rows = Array.prototype.slice.call(document.querySelectorAll("#matrix tbody tr"));
  function apply() {
    var q = text.value.trim().toLowerCase();
    var s = stage.value;
    var v = verdict.value;
    var n = 0;
    rows.forEach(function (row) {
      var verdicts = row.getAttribute("data-verdicts").split(" ");
      var ok = (!q || row.getAttribute("data-search").indexOf(q) !== -1) &&
        (!s || row.getAttribute("data-stage") === s) &&
        (!v || (v === "attention"
          ? verdicts.some(function (x) { return x === "error" || x === "fail" || x === "warn"; })
          : verdicts.indexOf(v) !== -1));
      row.hidden = !ok;
      if (ok) { n += 1; }
    });
    shown.textContent = String(n);
  }
  [text, stage, verdict].forEach(function (el) {
    el.addEventListener("input", apply);
    el.addEventListener("change", apply);
  });
  apply();
})();
