/*
 * Magnetophoretic editor: the parameter fields (order, bounds, units, labels, hints and the words
 * of their choices from the server's parameter rows, translated with OctoPrint's catalogue), the
 * values they give, and the local bounds check (with the server's bounds). Added to the editor's view model by `addFields(self)`.
 */
(function () {
    // the editor's one text formatter (editor_view.js, loaded first)
    var format = function (text, values) { return window.MagnetophoreticEditor.format(text, values); };

    function addFields(self) {
        /* One field (the template mag-field-template) from a server row `p` (a geometry.schema
         * Field); its element ids are `ids.id`, `ids.slider`, `ids.group` + the key. Labels, hints
         * and choices are the row's words, in OctoPrint's catalogue. */
        self.makeField = function (p, ids, choiceText) {
            choiceText = choiceText || {};
            var kind = p.kind === "bool" ? "bool" : (p.choices ? "choice" : "number");
            var f = {key: p.key, id: ids.id + p.key, sliderId: ids.slider + p.key, groupId: ids.group + p.key,
                     kind: kind, label: p.label ? gettext(p.label) : p.key, hint: p.hint ? gettext(p.hint) : "",
                     unit: p.unit, step: p.step || 0.1, lo: ko.observable(p.lo), hi: ko.observable(p.hi),
                     off: p.off === undefined ? null : p.off};  // the value that turns it off (0: none)
            f.value = ko.observable(kind === "number" ? String(p.default) : p.default);
            f.initial = f.value();  // what "reset to defaults" gives back
            f.choices = (p.choices || []).filter(function (c) { return c !== null; }).map(function (c) {
                return {value: c, text: choiceText[c] ? gettext(choiceText[c]) : c};
            });
            f.rangeText = ko.pureComputed(function () {
                return "(" + self.msg("range") + " " + f.lo() + "–" + f.hi() + " " + f.unit + ")";
            });
            f.visible = ko.pureComputed(function () { return true; });
            /* This field's own range error, beside it while typing (no request needed). */
            f.error = ko.pureComputed(function () {
                if (kind !== "number") return "";
                if (f.off !== null && parseFloat(f.value()) === f.off) return "";
                return window.MagnetophoreticEditor.rangeError(f.value(), f.lo(), f.hi(), f.unit);
            });
            return f;
        };

        self.makeFields = function (table, shown, choiceText) {
            // the fields the editor shows, in order, come with the parameters (geometry.job.SHOWN)
            var byKey = {};
            table.forEach(function (p) { byKey[p.key] = p; });
            var fields = shown.map(function (key) {
                var f = self.makeField(byKey[key], {id: "mag-param-", slider: "mag-slider-", group: "mag-field-"},
                                       choiceText);
                if (key === "fine_region") f.value("+z");
                if (key === "fine_size") f.lo(0);
                f.initial = f.value();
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
            if (self.paintParams) $.extend(out, self.paintParams());  // editor_paint.js
            return out;
        };

        /* Local bounds check first: an out-of-range value gets its message without a request
         * (each field shows its own; this is the first, by its label). */
        self.localError = function () {
            var bad = null;
            self.fields().forEach(function (f) {
                if (!bad && f.error()) bad = f.label + ": " + f.error();
            });
            if (!bad && self.regionError && self.regionError()) bad = self.regionError();
            return bad;
        };
    }

    window.MagnetophoreticEditor = $.extend(window.MagnetophoreticEditor || {}, {addFields: addFields});
})();
