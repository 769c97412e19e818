/*
 * Magnetophoretic editor: the parameter fields (their labels, hints and choices from the page's
 * translated text; their order, bounds and units from the server's parameter table), the values
 * they give, and the local bounds check. Added to the editor's view model by `addFields(self)`.
 */
(function () {
    function addFields(self) {
        self.readText = function () {
            $("#mag-editor-text [data-field]").each(function () {
                self.text.labels[$(this).data("field")] = $(this).attr("data-label");
                self.text.hints[$(this).data("field")] = $(this).attr("data-hint");
            });
            $("#mag-editor-text [data-choice]").each(function () {
                self.text.choices[$(this).attr("data-choice")] = $(this).attr("data-text");
            });
            $("#mag-editor-text [data-msg]").each(function () {
                self.text.msg[$(this).attr("data-msg")] = $(this).attr("data-text");
            });
        };

        self.makeFields = function (table, shown) {
            // the fields the editor shows, in order, come with the parameters (geometry.job.SHOWN)
            var byKey = {};
            table.forEach(function (p) { byKey[p.key] = p; });
            var fields = shown.map(function (key) {
                var p = byKey[key], kind = p.kind === "bool" ? "bool" : (p.choices ? "choice" : "number");
                var f = {key: key, kind: kind, label: self.text.labels[key] || key, hint: self.text.hints[key] || "",
                         unit: p.unit, step: p.step || 0.1, lo: ko.observable(p.lo), hi: ko.observable(p.hi)};
                var initial = p.default;
                if (key === "fine_region") initial = "+z";
                if (key === "fine_size") f.lo(0);
                f.value = ko.observable(kind === "number" ? String(initial) : initial);
                f.choices = (p.choices || []).filter(function (c) { return c !== null; }).map(function (c) {
                    return {value: c, text: self.text.choices[c] || c};
                });
                f.rangeText = ko.pureComputed(function () {
                    return "(" + self.msg("range") + " " + f.lo() + "–" + f.hi() + " " + f.unit + ")";
                });
                f.visible = ko.pureComputed(function () { return true; });
                return f;
            });
            var get = function (k) { return fields.filter(function (f) { return f.key === k; })[0]; };
            // the cell size's limits follow the shape and the needle gauge (the paper's bounds)
            var shape = get("shape"), size = get("cell_size"), fine = get("fine_size");
            var applySizes = function () {
                var b = self.sizes[shape.value()];
                if (!b) return;
                size.lo(b[0]);
                size.hi(b[1]);
                fine.hi(b[1]);
            };
            shape.value.subscribe(applySizes);
            applySizes();
            get("region_angle").visible = ko.pureComputed(function () { return get("region").value() !== "all"; });
            ["fine_region", "fine_angle"].forEach(function (k) {
                get(k).visible = ko.pureComputed(function () { return parseFloat(fine.value()) > 0; });
            });
            fields.forEach(function (f) { f.value.subscribe(self.schedulePreview); });
            self.fields(fields);
        };

        self.params = function () {
            var out = {};
            self.fields().forEach(function (f) {
                var v = f.value();
                out[f.key] = f.kind === "number" ? parseFloat(v) : v;
            });
            if (!(out.fine_size > 0)) {
                out.fine_size = 0;
                out.fine_region = null;
            }
            return out;
        };

        /* Local bounds check first: an out-of-range value gets its message without a request. */
        self.localError = function () {
            var bad = null;
            self.fields().forEach(function (f) {
                if (bad || f.kind !== "number") return;
                var v = parseFloat(f.value());
                if (f.key === "fine_size" && v === 0) return;
                if (f.key === "model_size" && v === 0) return;
                if (!isFinite(v) || v < f.lo() - 1e-9 || v > f.hi() + 1e-9) {
                    bad = f.label + ": " + f.value() + " " + f.unit + " — " + self.msg("range") + " " + f.lo() +
                        "–" + f.hi() + " " + f.unit;
                }
            });
            return bad;
        };
    }

    window.MagnetophoreticEditor = $.extend(window.MagnetophoreticEditor || {}, {addFields: addFields});
})();
