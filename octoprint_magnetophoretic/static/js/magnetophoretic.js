/*
 * Magnetophoretic: settings tab and injector panel.
 */
$(function () {
    var API = "plugin/magnetophoretic";

    function MagnetophoreticViewModel(parameters) {
        var self = this;
        self.settingsViewModel = parameters[0];
        self.loginState = parameters[1];
        self.printerState = parameters[2];

        self.settings = function () {
            return self.settingsViewModel.settings.plugins.magnetophoretic;
        };
        self.injectorMode = ko.observable(false);
        self.needleDown = ko.observable(false);
        self.printing = ko.observable(false);
        self.operational = ko.observable(false);
        self.profileProblem = ko.observable(null);
        self.volumeProblem = ko.observable(null);
        self.firmwareProblem = ko.observable(null);
        self.designs = ko.observableArray([]);
        /* The settings' problems, from the server's last check: {message, keys} */
        self.problems = ko.observableArray([]);
        self.errors = ko.pureComputed(function () {
            return self.problems().map(function (p) { return p.message; });
        });
        self.canInject = ko.observable(false);
        self.canEditHardware = ko.observable(false);
        self.volume = ko.observable(50);
        self.progressPath = ko.observable("");
        self.progressPercent = ko.observable(0);

        self.canAct = ko.pureComputed(function () {
            return self.canInject() && self.operational() && !self.printing();
        });

        // steps/ml helper: steps per turn * microsteps / pitch = steps per mm of plunger;
        // a mm of plunger moves pi d^2 / 4 mm^3 = µl
        self.helperSteps = ko.observable(200);
        self.helperMicro = ko.observable(16);
        self.helperPitch = ko.observable(8);
        self.helperBarrel = ko.observable(21.7);
        self.helperResult = ko.pureComputed(function () {
            var perMm = parseFloat(self.helperSteps()) * parseFloat(self.helperMicro()) / parseFloat(self.helperPitch());
            var ulPerMm = Math.PI * Math.pow(parseFloat(self.helperBarrel()), 2) / 4.0;
            var value = perMm / (ulPerMm / 1000.0);
            return isFinite(value) && value > 0 ? value.toFixed(1) : "–";
        });
        self.applyHelper = function () {
            var value = parseFloat(self.helperResult());
            if (isFinite(value)) {
                self.settings().syringe.steps_per_ml(value);
            }
        };

        var HARDWARE = ["injector", "syringe", "dump", "brush", "marlin", "firmware", "magnet"];
        self.editable = function (key) {
            return HARDWARE.indexOf(key.split(".")[0]) < 0 || self.canEditHardware();
        };

        self.applyStatus = function (status) {
            self.injectorMode(!!status.injector_mode);
            self.needleDown(!!status.needle_down);
            if (status.printing !== undefined) self.printing(!!status.printing);
            if (status.operational !== undefined) self.operational(!!status.operational);
            if (status.profile_problem !== undefined) self.profileProblem(status.profile_problem);
            if (status.volume_problem !== undefined) self.volumeProblem(status.volume_problem);
            if (status.firmware_problem !== undefined) self.firmwareProblem(status.firmware_problem);
            if (status.designs !== undefined) self.designs(status.designs);
            if (status.permissions) {
                self.canInject(!!status.permissions.injector);
                self.canEditHardware(!!status.permissions.hardware);
            }
        };

        self.requestStatus = function () {
            if (!self.loginState.isUser()) return;
            OctoPrint.get(OctoPrint.getSimpleApiUrl("magnetophoretic")).done(self.applyStatus);
        };

        self.command = function (command, data) {
            return OctoPrint.simpleApiCommand("magnetophoretic", command, data || {})
                .done(function (response) {
                    if (response && response.injector_mode !== undefined) self.applyStatus(response);
                })
                .fail(function (xhr) {
                    self.notify("error", (xhr.responseJSON && xhr.responseJSON.error) || xhr.statusText);
                });
        };

        /* The first move from the panel after connecting asks what must be true first (the head
         * and the syringe move with no print to say where they are); once per connection. */
        self.firstMoveConfirmed = false;
        self.guarded = function (run) {
            if (self.firstMoveConfirmed) return run();
            showConfirmationDialog({
                title: gettext("The injector's first move"),
                message: gettext("The printer will move the syringe, the needle or the tool. Before the first move since connecting: the bed is clear, the needle is raised or clear of the bed, and the syringe is mounted and loaded."),
                question: gettext("Move now?"),
                proceed: gettext("Move"),
                proceedClass: "primary",
                dialogClass: "mag-first-move",
                onproceed: function () {
                    self.firstMoveConfirmed = true;
                    run();
                }
            });
        };
        self.toggleMode = function () {
            self.guarded(function () { self.command("injector_mode", {enabled: !self.injectorMode()}); });
        };
        self.toggleNeedle = function () {
            self.guarded(function () { self.command("needle", {down: !self.needleDown()}); });
        };
        self.prime = function () {
            self.guarded(function () { self.command("prime", {volume_ul: parseFloat(self.volume())}); });
        };
        self.retract = function () {
            self.guarded(function () { self.command("retract", {volume_ul: parseFloat(self.volume())}); });
        };
        self.testInject = function () {
            self.guarded(function () { self.command("test_inject", {volume_ul: parseFloat(self.volume())}); });
        };
        self.fixProfile = function () {
            self.command("fix_profile").done(self.requestStatus);
        };

        self.openInEditor = function (design) {
            var editor = window.MagnetophoreticEditor;
            if (!editor || !editor.openDesign) return;
            $("#settings_dialog").modal("hide");
            editor.openDesign(design.id);
        };
        self.deleteDesign = function (design) {
            self.command("delete_design", {design: design.id}).done(self.requestStatus);
        };
        self.uploadDesign = function (overwrite) {
            var input = document.getElementById("magnetophoretic-design-upload");
            if (!input.files.length) return;
            var form = new FormData();
            for (var i = 0; i < input.files.length; i++) form.append("file", input.files[i]);
            if (overwrite === true) form.append("overwrite", "true");
            OctoPrint.postFormData(API + "/designs", form)
                .done(function (response) {
                    self.designs(response.designs);
                    input.value = "";
                })
                .fail(function (xhr) {
                    var reason = (xhr.responseJSON && xhr.responseJSON.error) || xhr.statusText;
                    // a design of that name is stored: replacing it is the user's explicit choice
                    if (xhr.status === 409 && overwrite !== true && /replace it explicitly/.test(reason)
                            && window.confirm(reason + "\n\n" + gettext("Replace the stored design?"))) {
                        self.uploadDesign(true);
                        return;
                    }
                    self.notify("error", reason);
                });
        };

        self.associatePath = ko.observable("");
        self.associateDesign = ko.observable();
        self.associate = function () {
            var path = self.associatePath(), design = self.associateDesign();
            self.command("associate", {path: path, design: design}).done(function () {
                self.command("process", {path: path, design: design}).done(function (response) {
                    if (response.ok) {
                        self.notify("success", response.path);
                    } else {
                        self.notify("error", response.error);
                    }
                });
            });
        };

        /* The settings checked as a whole (cross checks: the syringe's fill against its
         * capacity, ...) by the server, in the page's words, each beside the fields it names;
         * while the dialog is open, again a moment after each change. */
        self.validate = function () {
            var data = ko.mapping.toJS(self.settings());
            return self.command("validate_settings", {settings: data}).done(function (response) {
                self.problems(response.problems || []);
            });
        };
        /* What is wrong with one field: a number outside [lo, hi] at once, as typed; else the
         * server's last problem naming it. */
        self.fieldProblem = function (key, value, lo, hi, unit) {
            if (lo !== undefined && hi !== undefined) {
                var out = window.MagnetophoreticEditor.rangeError(ko.unwrap(value), lo, hi, unit);
                if (out) return out;
            }
            var found = self.problems().filter(function (p) { return (p.keys || []).indexOf(key) >= 0; })[0];
            return found ? found.message : "";
        };
        self.dialogOpen = ko.observable(false);
        ko.computed(function () {
            if (!self.dialogOpen()) return;
            var all;
            try {
                all = ko.toJS(self.settings());  // every value: a dependency
            } catch (e) {
                return;
            }
            if (all) ko.ignoreDependencies(self.validate);
        }).extend({rateLimit: {timeout: 600, method: "notifyWhenChangesStop"}});

        // every notification goes through here: PNotify inserts text and title as markup unless
        // told to escape them, and server messages carry file names and file content
        self.pnotify = function (options) {
            return new PNotify($.extend({text_escape: true, title_escape: true}, options));
        };

        self.notify = function (level, text) {
            self.pnotify({
                title: gettext("Magnetophoretic"),
                text: String(text === undefined || text === null ? "" : text),
                type: level === "warning" ? "notice" : level,
                hide: level !== "error"
            });
        };

        self.onBeforeBinding = self.requestStatus;
        self.onUserLoggedIn = self.requestStatus;
        self.onSettingsShown = function () {
            self.problems([]);
            self.requestStatus();
            self.dialogOpen(true);
        };
        self.onSettingsHidden = function () { self.dialogOpen(false); };
        self.onSettingsBeforeSave = self.validate;
        self.fromCurrentData = function (data) {
            if (data && data.state && data.state.flags) {
                self.printing(!!(data.state.flags.printing || data.state.flags.paused));
                if (!data.state.flags.operational) self.firstMoveConfirmed = false;  // asked again after a reconnect
                self.operational(!!data.state.flags.operational);
            }
        };
        self.onDataUpdaterPluginMessage = function (plugin, data) {
            if (plugin !== "magnetophoretic") return;
            if (data.type === "state") {
                self.applyStatus(data.state);
            } else if (data.type === "progress") {
                self.progressPath(data.progress < 1 ? data.path : "");
                self.progressPercent(Math.round(100 * data.progress));
            } else if (data.type === "ask_unprocessed") {
                self.pnotify({
                    title: gettext("Unprocessed design G-code"),
                    text: String(data.text || ""),
                    type: "notice",
                    hide: false,
                    confirm: {
                        confirm: true,
                        buttons: [
                            {text: gettext("Print without injections"), click: function (notice) {
                                OctoPrint.job.resume();
                                notice.remove();
                            }},
                            {text: gettext("Cancel the print"), addClass: "btn-danger", click: function (notice) {
                                OctoPrint.job.cancel();
                                notice.remove();
                            }}
                        ]
                    },
                    buttons: {closer: false, sticker: false},
                    history: {history: false}
                });
            } else if (data.type === "notify" || data.type === "processed" || data.type === "designs") {
                self.notify(data.level || "success", data.text);
                if (data.type === "designs") self.requestStatus();
            }
        };
    }

    OCTOPRINT_VIEWMODELS.push({
        construct: MagnetophoreticViewModel,
        dependencies: ["settingsViewModel", "loginStateViewModel", "printerStateViewModel"],
        elements: ["#magnetophoretic_settings", "#magnetophoretic_injector"]
    });
});
