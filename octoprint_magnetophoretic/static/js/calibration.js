/*
 * Magnetophoretic: the calibration wizard (first-run wizard and the modal opened from the settings
 * tab and the injector panel; calibration.py does the work, every value checked there).
 */
$(function () {
    var URL = "plugin/magnetophoretic/calibration";

    function CalibrationViewModel(parameters) {
        var self = this;
        self.loginState = parameters[0];
        self.printerState = parameters[1];

        self.steps = [
            {key: "firmware", title: gettext("1 Firmware")}, {key: "steps", title: gettext("2 Syringe steps")},
            {key: "drop", title: gettext("3 Needle drop")}, {key: "xy", title: gettext("4 Needle offset")},
            {key: "wells", title: gettext("5 Check wells")}, {key: "places", title: gettext("6 Fork, brush, dump")},
            {key: "magnet", title: gettext("7 Magnet")}, {key: "first_print", title: gettext("8 First print")}
        ];
        self.step = ko.observable("firmware");
        self.state = ko.observable({});
        self.error = ko.observable("");
        self.saved = ko.observable("");
        self.busy = ko.observable(false);
        self.ml = ko.observable(2);
        self.grams = ko.observable("");
        self.liquid = ko.observable("water");
        self.jogStep = ko.observable(0.1);
        self.jogSteps = ko.observableArray([0.02, 0.1, 0.5, 1]);
        self.wellRows = ko.observableArray([]);
        self.canInjectPerm = ko.observable(false);
        self.canHardware = ko.observable(false);

        self.printing = ko.pureComputed(function () {
            return self.printerState.isPrinting() || self.printerState.isPaused();
        });
        self.whyNot = ko.pureComputed(function () {
            if (!self.canInjectPerm()) return gettext("You need the permission to control the injector.");
            if (!self.printerState.isOperational()) return gettext("Connect the printer first.");
            if (self.printing()) return gettext("Calibration waits until the print has finished.");
            return "";
        });
        self.canInject = ko.pureComputed(function () { return self.canInjectPerm() && !self.busy(); });
        self.canMove = ko.pureComputed(function () { return !self.whyNot() && !self.busy(); });
        self.canSave = ko.pureComputed(function () { return self.canHardware() && !self.busy(); });
        self.position = ko.pureComputed(function () { return self.state().position || null; });
        self.positionText = ko.pureComputed(function () {
            var p = self.position();
            return p ? "X" + p[0].toFixed(2) + " Y" + p[1].toFixed(2) + " Z" + p[2].toFixed(2) : "";
        });
        self.proposal = ko.pureComputed(function () { return self.state().proposal || []; });
        self.firmwareAsking = ko.pureComputed(function () {
            var f = self.state().firmware;
            return !!f && f.state === "asking";
        });
        self.firstPrint = ko.pureComputed(function () {
            var f = self.state().first_print;
            if (!f) return "";
            return {designing: gettext("Designing the test panel…"), slicing: gettext("Slicing it with this printer's profile…"),
                    printing: gettext("Printing: it pauses before the first injection. Resume and watch the needle enter the first cell."),
                    failed: gettext("It did not work:") + " " + (f.error || "")}[f.state] || "";
        });
        self.findings = ko.pureComputed(function () {
            var f = self.state().firmware;
            return f && f.findings ? f.findings : [];
        });

        self.apply = function (state) {
            self.state(state || {});
            var perms = (state && state.permissions) || {};
            self.canInjectPerm(!!perms.injector);
            self.canHardware(!!perms.hardware);
            if (state && state.jog_steps) self.jogSteps(state.jog_steps);
            var margins = (state && state.well_margins) || [];
            if (self.wellRows().length !== margins.length) {
                self.wellRows(margins.map(function (m) { return {margin: m, entered: ko.observable(false)}; }));
            }
            var first = state && state.first_print;
            if ((state && state.firmware && state.firmware.state === "asking")
                    || (first && (first.state === "designing" || first.state === "slicing"))) {
                setTimeout(self.refresh, 1000);
            }
        };
        self.refresh = function () {
            return OctoPrint.get(URL).done(self.apply);
        };
        self.act = function (action, data) {
            self.busy(true);
            self.error("");
            self.saved("");
            var body = $.extend({action: action}, data || {});
            return OctoPrint.postJson(URL, body).done(function (state) {
                self.apply(state);
                if (action === "save" && state.saved) {
                    self.saved(gettext("Saved:") + " " + state.saved.map(function (r) {
                        return r.label + " " + r.old + " → " + r["new"] + " " + r.unit;
                    }).join(", "));
                }
            }).fail(function (xhr) {
                var body = xhr.responseJSON || {};
                self.error(body.error || body.description || (xhr.status + " " + xhr.statusText));
            }).always(function () { self.busy(false); });
        };
        self.jog = function (x, y, z) {
            var d = parseFloat(self.jogStep());
            return self.act("jog", {dx: x * d, dy: y * d, dz: z * d});
        };
        self.wellsDone = function () {
            var entered = self.wellRows().filter(function (r) { return r.entered(); }).map(function (r) { return r.margin; });
            return self.act("wells_entered", {margins: entered});
        };
        self.open = function () {
            self.refresh();
            $("#magnetophoretic_calibration_modal").modal("show");
        };
        window.MagnetophoreticCalibration = self;

        self.onUserLoggedIn = self.onUserPermissionsChanged = function () { self.refresh(); };
        self.onUserLoggedOut = function () { self.canInjectPerm(false); self.canHardware(false); };
        self.onWizardShow = self.refresh;
    }

    OCTOPRINT_VIEWMODELS.push({
        construct: CalibrationViewModel,
        dependencies: ["loginStateViewModel", "printerStateViewModel"],
        elements: ["#wizard_plugin_magnetophoretic", "#magnetophoretic_calibration_modal"]
    });
});
