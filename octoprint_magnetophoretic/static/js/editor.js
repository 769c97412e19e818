/*
 * Magnetophoretic: the design editor tab (model -> cells preview -> generate -> slice -> print).
 * Its view model; the parameter fields are editor_fields.js, the 3D view editor_view.js, the
 * server's routes editor_api.js, the plan view and its chart editor_plan.js, the Draw step
 * editor_draw.js.
 */
$(function () {
    var M = window.MagnetophoreticEditor, View = M.View, decode = M.decode, format = M.format, api = M.api;
    /* What the editor says, in OctoPrint's catalogue (gettext is there once OctoPrint has started). */
    var MESSAGES = null;
    function messages() {
        return MESSAGES || (MESSAGES = {
            range: gettext("range"),
            model: gettext("model"),
            cells: gettext("generated cells"),
            starting: gettext("starting"),
            load: gettext("loading and repairing the model"),
            shell: gettext("offsetting the shell"),
            cellstage: gettext("placing the cells and resolving overlaps"),
            erasing: gettext("checking the eraser's reach from inside"),
            body: gettext("subtracting the cells from the shell"),
            writing: gettext("writing the files"),
            check: gettext("checking injection points"),
            done: gettext("done"),
            failed: gettext("failed"),
            cancelled: gettext("cancelled"),
            slicing: gettext("slicing…"),
            processing: gettext("sliced; adding the injections…"),
            ready: gettext("ready to print"),
            afterlayer: gettext("After layer {layer}: {cells} cells ({ids})"),
            summary: gettext("{cells} cells ({adjusted} adjusted, {dropped} dropped, {injectable} injectable), {ml} ml in the cells; body {triangles} triangles; worst offset deviation {dev} mm."),
            plantotal: gettext("{blocks} injection stops, {cells} cells, {ml} ml, {minutes} min added."),
            strategies: gettext("Injections with the paper's rule: {hblocks} stops, +{hmin} min, {hml} ml purged, cells {hfill} % full; with the fewest stops: {fblocks} stops, +{fmin} min, {fml} ml purged, cells {ffill} % full (setting Planning: Injection layers)."),
            paperrule: gettext("(The paper's rule, each cell at its highest layer: {blocks} stops, {minutes} min, {ml} ml purged.)")
        });
    }

    function MagnetophoreticEditorViewModel(parameters) {
        var self = this;
        self.loginState = parameters[0];
        self.printerState = parameters[1];
        self.access = parameters[2];
        self.view = null;

        self.models = ko.observableArray([]);
        self.modelPath = ko.observable();
        self.fields = ko.observableArray([]);
        self.error = ko.observable("");
        self.repairs = ko.observableArray([]);
        self.figures = ko.observable(null);
        self.status = ko.observableArray([]);
        self.busy = ko.observable(false);
        self.viewNote = ko.observable("");
        self.previews = ko.observable(0);  // previews shown so far (the view's note carries it)
        self.designName = ko.observable("");
        self.job = ko.observable(null);
        self.result = ko.observable(null);
        self.slicerReady = ko.observable(true);
        self.sliceState = ko.observable("");
        self.processedPath = ko.observable("");
        self.processedFiles = ko.observableArray([]);
        self.planPath = ko.observable();
        self.plan = ko.observable(null);
        self.planIndex = ko.observable(0);
        self.sizes = {};
        self.gauge = 14;
        self.needleOd = 2.108;
        self.expectedGcode = null;

        self.canUpload = ko.pureComputed(function () {
            self.loginState.currentUser();
            return self.perm("FILES_UPLOAD");
        });
        self.running = ko.pureComputed(function () {
            var job = self.job();
            return !!job && (job.state === "running" || job.state === "cancelling");
        });
        self.progress = ko.pureComputed(function () {
            var job = self.job();
            return job ? (job.progress || 0) : 0;
        });
        self.stageText = ko.pureComputed(function () {
            var job = self.job();
            if (!job) return "";
            if (job.state === "failed") return self.msg("failed") + ": " + self.worded(job.error);
            if (job.state === "cancelled" || job.state === "done") return self.msg(job.state);
            var stage = (job.stage || "starting").split(" ")[0];
            var elapsed = Math.round((Date.now() / 1000) - job.started);
            return self.msg(stage === "cells" ? "cellstage" : stage) + " (" + elapsed + " s)";
        });
        self.defaultName = ko.pureComputed(function () {
            var path = self.modelPath() || "";
            return path.split("/").pop().replace(/\.[^.]+$/, "").replace(/[^A-Za-z0-9._-]+/g, "_");
        });
        self.canGenerate = ko.pureComputed(function () {
            return !self.generateWhy();
        });
        /* Why Generate (Slice, Print) is off, in words: shown beside the button and on hover. */
        self.generateWhy = ko.pureComputed(function () {
            if (!self.canUpload()) return gettext("You may not upload files, so you cannot store a design.");
            if (!self.modelPath()) return gettext("Pick or upload a model first.");
            if (self.running()) return gettext("A design is being generated.");
            if (self.localError()) return gettext("A value is out of its range (marked above).");
            if (self.error()) return gettext("Fix the problem shown above first.");
            return "";
        });
        self.sliceWhy = ko.pureComputed(function () {
            if (!self.perm("SLICE")) return gettext("You may not slice.");
            if (!self.result()) return gettext("Generate the design first.");
            if (self.sliceState() === self.msg("slicing")) return gettext("Slicing is under way.");
            return "";
        });
        self.printWhy = ko.pureComputed(function () {
            if (!self.perm("PRINT")) return gettext("You may not print.");
            if (!self.printerState.isOperational()) return gettext("The printer is not connected (Connection, left).");
            if (self.printerState.isPrinting() || self.printerState.isPaused()) return gettext("Another print is running.");
            if (!self.processedPath()) return gettext("Slice the design first.");
            return "";
        });
        self.canSlice = ko.pureComputed(function () { return !self.sliceWhy(); });
        self.canPrint = ko.pureComputed(function () { return !self.printWhy(); });

        /* -- the workspace: what the view shows (its legend follows), whose figures the panel
         * gives, the stepper (done steps ticked, the first undone one current), help per step */
        self.viewMode = ko.observable("preview");  // preview | design | plan | draw
        self.figuresSource = ko.observable(null);  // {kind: "preview" | "design", name}
        self.viewTitle = ko.pureComputed(function () {
            var mode = self.viewMode(), r = self.result(), model = self.modelPath() || "";
            if (mode === "draw") return format(gettext("Drawing on {file}"), {file: self.drawPath() || ""});
            if (mode === "plan" && r) return format(gettext("Design {name}: the cells of one injection stop"), {name: r.design_id});
            if (mode === "design" && r) return format(gettext("Design {name}: the generated cells"), {name: r.design_id});
            return model ? format(gettext("Preview of {model}: the cells these parameters place"), {model: model}) : "";
        });
        self.figuresOf = ko.pureComputed(function () {
            var src = self.figuresSource();
            if (!src) return "";
            return src.kind === "design" ?
                format(gettext("Figures of the generated design {name} ({strategy})."), {name: src.name, strategy: src.strategy}) :
                format(gettext("Estimates for the preview of {model} with these parameters (not generated yet)."), {model: src.name});
        });
        /* the generated design's cells coloured by injection (status) or by the eraser's reach */
        self.colourBy = ko.observable("inject");  // inject | erase
        self.eraseStatus = ko.observableArray([]);  // per cell: erasable | not_erasable (none: not checked)
        self.eraseCount = function (kind) {
            return self.eraseStatus().filter(function (s) { return s === kind; }).length;
        };
        self.showDesignCells = function () {
            if (!self.cellData || !self.view || !self.view.ready) return;
            var byErase = self.colourBy() === "erase" && self.eraseStatus().length;
            self.view.setCells(self.cellData.triangles, self.cellData.counts,
                               byErase ? self.eraseStatus() : self.cellData.status);
            self.viewMode("design");
        };
        self.colourBy.subscribe(function () { if (self.viewMode() === "design") self.showDesignCells(); });
        self.legendNote = ko.pureComputed(function () {
            var mode = self.viewMode();
            if (mode === "design" && self.colourBy() === "erase") {
                return gettext("reached by the eraser's magnet from inside, through the access opening, or not");
            }
            if (mode === "design") return gettext("injectable with the needle at 0.2 mm layers or not");
            if (mode === "plan") return gettext("pick the stop with the slider in step 5");
            return "";
        });
        var printing = function () {
            var path = self.processedPath();
            return !!path && self.printerState.filepath && self.printerState.filepath() === path &&
                (self.printerState.isPrinting() || self.printerState.isPaused() || self.printerState.progress() === 100);
        };
        var STEPS = [
            ["model", gettext("Model"), function () { return !!self.modelPath(); }, gettext("Pick or upload a model.")],
            ["cells", gettext("Cells"), function () { return !!self.figures() && !self.localError() && !self.error(); },
             gettext("Set the cells until the preview suits you.")],
            ["generate", gettext("Generate"), function () { return !!self.result(); }, gettext("Generate the design.")],
            ["slice", gettext("Slice"), function () { return !!self.processedPath(); }, gettext("Slice the body.")],
            ["print", gettext("Print"), printing, gettext("Print the processed file.")],
            ["draw", gettext("Draw"), function () { return !!self.drawStored(); }, gettext("Draw a picture on the print.")]
        ];
        self.steps = STEPS.map(function (row, i) {
            return {key: row[0], n: i + 1, label: row[1], why: row[3], done: ko.pureComputed(row[2])};
        });
        self.steps.forEach(function (step, i) {
            step.current = ko.pureComputed(function () {
                for (var k = 0; k < i; k++) if (!self.steps[k].done()) return false;
                return !step.done();
            });
        });
        self.goStep = function (step) {
            var section = document.getElementById("mag-step-" + step.key);
            var top = document.getElementById("mag-workspace-top");
            if (!section) return;
            // below the sticky view (and OctoPrint's fixed navbar)
            var cover = (top && $(top).css("position") === "sticky" ? top.getBoundingClientRect().height : 0) +
                navbarCover() + 8;
            window.scrollTo({top: window.pageYOffset + section.getBoundingClientRect().top - cover, behavior: "smooth"});
        };
        /* OctoPrint's navbar, when it stays at the top (fixed), covers that much of the window. */
        function navbarCover() {
            var bar = $("#navbar");
            return bar.length && bar.css("position") === "fixed" ? Math.round(bar.outerHeight()) : 0;
        }
        self.helpOpen = ko.observable("");
        self.toggleHelp = function (key) { self.helpOpen(self.helpOpen() === key ? "" : key); };

        self.msg = function (key) { return messages()[key] || key; };
        self.count = function (status) {
            return self.status().filter(function (s) { return s === status; }).length;
        };
        self.perm = function (name) {
            var p = self.access.permissions && self.access.permissions[name];
            return !!p && self.loginState.hasPermission(p);
        };
        self.duration = function (seconds) {
            var m = Math.round(seconds / 60);
            return m >= 60 ? Math.floor(m / 60) + " h " + (m % 60) + " min" : m + " min";
        };
        self.mixtureText = function (g) {
            if (!g) return "";
            return g.mineral_oil.toFixed(1) + " g " + gettext("mineral oil") + ", " + g.talc.toFixed(1) + " g " +
                gettext("talc") + ", " + g.iron_powder.toFixed(1) + " g " + gettext("iron powder") + ", " +
                g.dye.toFixed(1) + " g " + gettext("dye");
        };
        self.resultText = function () {
            var r = self.result();
            if (!r || !r.summary) return "";
            var s = r.summary;
            var text = format(self.msg("summary"), {cells: s.cells, adjusted: s.adjusted, dropped: s.dropped,
                                                    injectable: s.injectable, ml: s.liquid_ml.toFixed(2),
                                                    triangles: s.triangles, dev: s.deviation_mm.toFixed(2)});
            var h = s.strategies && s.strategies.highest, f = s.strategies && s.strategies.fewest_stops;
            if (h && f) {  // the two planning strategies, for the setting Planning > Injection layers
                text += " " + format(self.msg("strategies"), {
                    hblocks: h.blocks, hmin: Math.round(h.added_time_s / 60), hml: h.purge_ml.toFixed(2),
                    hfill: Math.round(100 * (h.fill_mean || 0)), fblocks: f.blocks, fmin: Math.round(f.added_time_s / 60),
                    fml: f.purge_ml.toFixed(2), ffill: Math.round(100 * (f.fill_mean || 0))});
            }
            return text;
        };
        self.strategyText = function (key) {
            return key === "fewest_stops" ? gettext("the fewest stops") : gettext("each cell at its highest layer");
        };
        self.downloadUrl = function (kind) {
            var r = self.result();
            return r ? api.downloadUrl(r.design_id, kind) : "#";
        };

        /* -- parameters: editor_fields.js; the painting: editor_paint.js */
        M.addFields(self);
        M.addPainting(self);
        M.painter = self.painter;  // (for scripts: screenOf a model point, the painting)

        /* -- preview */
        var timer = null, sequence = 0, loadedKey = null;
        self.schedulePreview = function () {
            if (timer) clearTimeout(timer);
            timer = setTimeout(self.preview, 250);
        };

        /* A refusal in the user's words: a parameter's key in it (cell_size) becomes its label. */
        self.requestError = function (xhr) { return self.worded(api.error(xhr)); };
        self.worded = function (text) {
            text = String(text || "");
            self.fields().concat(self.drawFields ? self.drawFields() : []).forEach(function (f) {
                if (f.key.indexOf("_") > 0) text = text.split(f.key).join("\u201c" + f.label + "\u201d");
            });
            return text;
        };

        self.preview = function () {
            timer = null;
            if (!self.modelPath() || !self.view) return;
            var problem = self.localError();
            if (problem) {
                ++sequence;  // a preview still on its way answers for values no longer there
                self.busy(false);
                self.error("");
                return;
            }
            // (the key asked with: the model answering after a change of its size or up axis,
            // before that change's preview goes out, is the model before the change)
            var mine = ++sequence, data = {path: self.modelPath(), params: self.params()}, key = self.modelKey();
            if (loadedKey !== key) delete data.params.paint;  // (of the model before)
            self.busy(true);
            var started = Date.now();
            if (loadedKey !== key) {  // the first view of a model takes its seconds: say why
                self.viewNote(gettext("loading and repairing the model…"));
            }
            var modelStep = loadedKey === key ? $.Deferred().resolve().promise() :
                api.model(data).done(function (reply) {
                    if (mine !== sequence) return;
                    if (self.applyUpGuess(reply.up_guess)) return;  // loaded again, the guessed side up
                    var positions = decode(reply.positions, Float32Array), indices = decode(reply.indices, Uint32Array);
                    self.view.setModel(positions, indices, reply.bounds);
                    self.paintModel(self.view.T, positions, indices, reply.paint);
                    self.repairs(reply.repairs || []);
                    loadedKey = key;
                });
            modelStep.then(function () {
                // (the painting is the model's now on show)
                return api.preview({path: data.path, params: self.params()});
            }).done(function (reply) {
                if (mine !== sequence || self.localError()) return;  // a newer change is on its way
                self.error("");
                self.status(reply.status);
                self.figures(reply.figures);
                self.figuresSource({kind: "preview", name: self.modelPath()});
                self.viewMode("preview");
                self.view.setOutlines(decode(reply.outlines, Float32Array), reply.counts, reply.status);
                self.previews(self.previews() + 1);
                self.viewNote(format(gettext("{n} cells previewed in {s} s"), {n: reply.counts.length, s: ((Date.now() - started) / 1000).toFixed(1)}));
            }).fail(function (xhr) {
                if (mine !== sequence) return;
                if (xhr.status === 429) {  // the preview is busy (another tab, another user): ask again
                    timer = setTimeout(self.preview, 500);
                    return;
                }
                self.error(self.requestError(xhr));
                self.figures(null);
                self.figuresSource(null);
                self.status([]);
                if (loadedKey !== self.modelKey()) self.view.clear("model");
                self.view.clear("outlines");
                self.view.render();
            }).always(function () {
                if (mine === sequence) self.busy(false);
            });
        };

        self.modelKey = function () {
            var p = self.params();
            return [self.modelPath(), p.model_size, p.up].join("|");
        };
        /* (for scripts) the model asked for is on show, its preview answered, none scheduled */
        M.previewSettled = function () { return !timer && !self.busy() && loadedKey === self.modelKey(); };

        /* The up axis, guessed from the model once per model (until the user picks one): the
         * axis whose lowest faces lie flat over the most area; said beside the model. */
        self.upChosen = false;
        self.upNote = ko.observable("");
        var guessing = false;
        self.applyUpGuess = function (guess) {
            var field = self.fields().filter(function (f) { return f.key === "up"; })[0];
            if (!guess || !field || self.upChosen) return false;
            self.upChosen = true;  // once per model: the user's change afterwards stands
            var axis = guess.axis.toUpperCase(), share = (100 * guess.base_share).toFixed(1);
            self.upNote(guess.base_share > 0.005 ?
                format(gettext("Up axis: {axis}, guessed from the model's flat base ({share} % of its surface); change it under Cells if it is wrong."),
                       {axis: axis, share: share}) :
                gettext("Up axis: Z, as in the file (the model has no flat base to go by); change it under Cells if it is wrong."));
            if (field.value() === guess.axis) return false;
            ++sequence;       // the preview on its way is for the other side up
            self.busy(true);  // until the new one (scheduled by the field's change) answers
            guessing = true;
            field.value(guess.axis);
            guessing = false;
            return true;
        };
        self.watchUp = function () {
            var field = self.fields().filter(function (f) { return f.key === "up"; })[0];
            if (field) field.value.subscribe(function () {
                if (!guessing) {
                    self.upChosen = true;
                    self.upNote("");
                }
            });
        };
        self.modelPath.subscribe(function (path) {
            self.painter.reset();
            if (!self.keepOpening) self.accessAt(null);  // a point of the model before
            self.upChosen = false;
            self.upNote("");
            loadedKey = null;
            self.result(null);
            self.processedPath("");
            self.sliceState("");
            self.error("");
            // nothing of the model before stays on show: its cells, its figures
            self.figures(null);
            self.figuresSource(null);
            self.status([]);
            self.eraseStatus([]);
            self.cellData = null;
            if (self.view && self.view.ready) {
                self.view.clear("outlines");
                self.view.clear("cells");
                self.view.clear("path");
                self.view.render();
            }
            self.schedulePreview();
        });

        /* -- models in OctoPrint's file list */
        self.refreshModels = function () {
            return OctoPrint.files.list(true).done(function (response) {
                var out = [];
                var walk = function (entries) {
                    (entries || []).forEach(function (e) {
                        if (e.type === "folder") walk(e.children);
                        else if (e.type === "model" && !/\.body\.stl$/i.test(e.name)) out.push({path: e.path, display: e.path});
                    });
                };
                walk(response.files);
                out.sort(function (a, b) { return a.path.localeCompare(b.path); });
                var current = self.modelPath();
                self.models(out);
                if (current) self.modelPath(current);
            });
        };

        /* A model file: checked here first (its kind, empty), then uploaded; what goes wrong is
         * said beside the Upload button and blocks nothing else. */
        self.uploadError = ko.observable("");
        self.uploading = ko.observable(false);
        self.uploadModel = function () {
            var input = document.getElementById("mag-editor-upload");
            self.uploadError("");
            if (!input.files.length) {
                self.uploadError(gettext("Choose a model file first."));
                return;
            }
            var file = input.files[0];
            if (!/\.(stl|obj|3mf|ply)$/i.test(file.name)) {
                self.uploadError(format(gettext("{name} is not a model: upload an STL, OBJ, 3MF or PLY file."), {name: file.name}));
                return;
            }
            if (!file.size) {
                self.uploadError(format(gettext("{name} is empty."), {name: file.name}));
                return;
            }
            if (self.maxModelBytes && file.size > self.maxModelBytes) {  // said now, not after the upload
                self.uploadError(format(gettext("{name} is {size} MB, larger than the editor takes ({limit} MB; Settings → Magnetophoretic → Limits: Largest model)."),
                                        {name: file.name, size: (file.size / 1e6).toFixed(1), limit: (self.maxModelBytes / 1e6).toFixed(1)}));
                return;
            }
            self.uploading(true);
            OctoPrint.files.upload("local", file).done(function (response) {
                var path = (response.files && response.files.local && response.files.local.path) || file.name;
                input.value = "";
                self.refreshModels().done(function () { self.modelPath(path); });
            }).fail(function (xhr) {
                self.uploadError(format(gettext("{name} was not uploaded: {reason}"), {name: file.name, reason: self.requestError(xhr)}));
            }).always(function () { self.uploading(false); });
        };

        /* -- generation */
        self.generate = function () {
            var data = {path: self.modelPath(), params: self.params(), name: self.designName() || self.defaultName()};
            self.result(null);
            self.processedPath("");
            self.sliceState("");
            api.generate(data).done(function (job) {
                self.job(job);
            }).fail(function (xhr) {
                self.error(self.requestError(xhr));
            });
        };
        self.cancel = function () {
            api.cancel().fail(function (xhr) { self.error(self.requestError(xhr)); });
        };
        self.applyJob = function (job) {
            var before = self.job();
            self.job(job);
            if (job && job.state === "done" && (!before || before.state !== "done" || !self.result())) {
                api.job().done(function (response) {
                    var full = response.job;
                    if (!full || !full.result) return;
                    var r = full.result;
                    r.summary = r.summary || {};
                    self.result(r);
                    var status = r.cells.map(function (c) { return c.status; });
                    self.status(status);
                    self.cellIds = r.cells.map(function (c) { return c.id; });
                    self.cellData = {triangles: decode(r.triangles, Float32Array), counts: r.counts, status: status};
                    self.eraseStatus(r.cells.every(function (c) { return c.erase !== undefined; }) ?
                        r.cells.map(function (c) { return c.erase === null ? "erasable" : "not_erasable"; }) : []);
                    if (r.summary.figures) {
                        self.figures(r.summary.figures);
                        self.figuresSource({kind: "design", name: r.design_id,
                                            strategy: self.strategyText(r.summary.figures.strategy)});
                    }
                    if (self.view && self.view.ready) {
                        self.showDesignCells();
                        self.viewNote(self.msg("cells") + ": " + status.length);
                    }
                    self.refreshModels();
                });
            }
        };

        /* -- the state that lasts: model, parameters and name kept on the server per user (a reload
         * finds them), undo / redo of parameter changes, reset to defaults, reset view */
        var restoring = false, applying = false, saveTimer = null;
        self.history = ko.observableArray([]);
        self.future = ko.observableArray([]);
        var lastParams = null;
        self.applyParams = function (values) {
            applying = true;
            try {
                self.fields().forEach(function (f) {
                    if (values[f.key] === undefined || values[f.key] === null) return;
                    f.value(f.kind === "number" ? String(values[f.key]) : values[f.key]);
                });
                self.applyPaintParams(values);
            } finally {
                applying = false;
            }
            lastParams = JSON.stringify(self.params());
        };
        self.restoreSession = function () {
            lastParams = JSON.stringify(self.params());
            var changed = function () {
                var now = JSON.stringify(self.params());
                if (!applying && !restoring && lastParams !== null && now !== lastParams) {
                    self.history.push(lastParams);
                    self.future.removeAll();
                }
                lastParams = now;
                self.saveSoon();
            };
            self.fields().forEach(function (f) { f.value.subscribe(changed); });
            // a stroke, a region's setting: undone and saved as a field's change is
            self.paintVersion.subscribe(function () {
                changed();
                if (!applying) self.schedulePreview();
            });
            api.session().done(function (state) { self.applySession(state); });
        };
        /* `state` ({model, params, name}) into the editor; `undoable`: the parameters it replaces
         * can be had back with Undo. */
        self.applySession = function (state, undoable) {
            if (undoable && state.params) {
                self.history.push(JSON.stringify(self.params()));
                self.future.removeAll();
            }
            restoring = true;
            try {
                if (state.params) {
                    self.applyParams($.extend({}, state.params, {paint: state.paint || null}));
                    if (state.params.up) self.upChosen = true;
                }
                if (state.name) self.designName(state.name);
            } finally {
                restoring = false;
            }
            if (state.model) {
                self.refreshModels().done(function () {
                    var up = self.upChosen;
                    if (self.modelPath() === state.model) self.schedulePreview();
                    self.keepOpening = true;  // (the opening picked comes with the state)
                    self.modelPath(state.model);
                    self.keepOpening = false;
                    self.upChosen = up || !!(state.params && state.params.up);
                });
            } else if (undoable) {
                self.schedulePreview();
            }
        };
        self.saveSoon = function () {
            if (restoring || !self.fields().length || !self.canUpload()) return;
            if (saveTimer) clearTimeout(saveTimer);
            saveTimer = setTimeout(function () {
                saveTimer = null;
                var params = self.params(), paint = params.paint;
                delete params.paint;  // kept beside the parameters (it may be large)
                api.saveSession({model: self.modelPath() || null, params: params, name: self.designName() || null,
                                 paint: paint || null});
            }, 800);
        };
        self.modelPath.subscribe(function () { self.saveSoon(); });
        self.designName.subscribe(function () { self.saveSoon(); });
        self.undo = function () {
            if (!self.history().length) return;
            self.future.push(JSON.stringify(self.params()));
            self.applyParams(JSON.parse(self.history.pop()));
            self.schedulePreview();
            self.saveSoon();
        };
        self.redo = function () {
            if (!self.future().length) return;
            self.history.push(JSON.stringify(self.params()));
            self.applyParams(JSON.parse(self.future.pop()));
            self.schedulePreview();
            self.saveSoon();
        };
        self.resetDefaults = function () {
            var defaults = {};
            self.fields().forEach(function (f) { defaults[f.key] = f.initial; });
            self.history.push(JSON.stringify(self.params()));
            self.future.removeAll();
            self.applyParams(defaults);
            self.schedulePreview();
            self.saveSoon();
        };
        self.resetView = function () {
            if (self.view && self.view.ready && self.view.lastBounds) self.view.frame(self.view.lastBounds);
        };

        /* -- a stored design back in the editor: its model (when it is among the uploads), its
         * parameters and its name, kept as this user's state */
        self.storedDesigns = ko.observableArray([]);
        self.openPick = ko.observable();
        self.openedNote = ko.observable("");
        self.refreshDesigns = function () {
            if (!self.perm("FILES_LIST")) return;
            OctoPrint.get("plugin/magnetophoretic/designs").done(function (response) {
                self.storedDesigns((response.designs || []).filter(function (d) { return !d.error; })
                                   .map(function (d) { return d.id; }));
            });
        };
        self.openDesign = function (id) {
            if (!id) return;
            self.openedNote("");
            api.open(id).done(function (state) {
                self.applySession(state, true);
                self.openedNote(state.model_missing ?
                    format(gettext("Opened {design}: its parameters are set. Its model {model} is not among the uploads: upload it to see and change the design."),
                           {design: state.design, model: state.model_missing}) :
                    format(gettext("Opened {design}: its model and parameters are set; change them and generate again."), {design: state.design}));
                if (window.location.hash !== "#tab_plugin_magnetophoretic") $("#tab_plugin_magnetophoretic_link a").tab("show");
            }).fail(function (xhr) { self.openedNote(self.requestError(xhr)); });
        };
        M.openDesign = function (id) { self.openDesign(id); };  // the settings' design table opens here too

        /* -- slice and print */
        self.slice = function () {
            var r = self.result();
            if (!r) return;
            var gcode = r.body_path.replace(/\.stl$/i, "") + ".gcode";
            self.expectedGcode = gcode;
            self.processedPath("");
            self.sliceState(self.msg("slicing"));
            self.sliceProgress(0);
            self.sliceNow(Date.now());
            self.sliceStarted(Date.now());
            self.sliceBody = r.body_path;
            OctoPrint.files.slice("local", r.body_path, {slicer: "magnetophoretic_cura", gcode: gcode,
                                                         profile: "_default", select: true})
                .fail(function (xhr) {
                    self.sliceState("");
                    self.error(self.requestError(xhr));
                });
        };
        /* A slice's face: CuraEngine's own progress (OctoPrint's slicingProgress), the time so
         * far, Cancel. */
        self.sliceProgress = ko.observable(0);
        self.sliceStarted = ko.observable(null);
        self.sliceNow = ko.observable(Date.now());
        self.slicing = ko.pureComputed(function () { return self.sliceState() === self.msg("slicing"); });
        self.sliceElapsed = ko.pureComputed(function () {
            var started = self.sliceStarted();
            if (!started || !self.slicing()) return "";
            var s = Math.max(0, Math.round((self.sliceNow() - started) / 1000));
            return format(gettext("{percent} %, {time} so far"),
                          {percent: Math.round(self.sliceProgress()), time: s < 60 ? s + " s" : Math.floor(s / 60) + " min " + (s % 60) + " s"});
        });
        setInterval(function () { if (self.slicing()) self.sliceNow(Date.now()); }, 1000);
        // OctoPrint's onSlicingProgress callback reads keys its message does not carry (model_path):
        // the message itself names the source (source_path) and the percentage
        OctoPrint.socket.onMessage("slicingProgress", function (message) {
            var d = (message && message.data) || {};
            if (self.slicing() && self.sliceBody && d.source_path === self.sliceBody && isFinite(d.progress)) {
                self.sliceProgress(Number(d.progress));
            }
        });
        self.cancelSlice = function () {
            if (!self.sliceBody) return;
            api.cancelSlice(self.sliceBody).fail(function (xhr) { self.error(self.requestError(xhr)); });
        };
        self.onEventSlicingCancelled = function (payload) {
            if (payload && self.expectedGcode && payload.gcode === self.expectedGcode) {
                self.sliceState(gettext("slicing cancelled"));
                self.expectedGcode = null;
            }
        };
        self.print = function () {
            OctoPrint.files.select("local", self.processedPath(), true).fail(function (xhr) {
                self.error(self.requestError(xhr));
            });
        };

        /* -- layer view of a processed file's plan: editor_plan.js */
        M.addPlan(self);

        /* -- a picture drawn by the magnet: editor_draw.js */
        M.addDraw(self);

        /* -- lifecycle */
        self.start = function () {
            if (self.view) return;
            self.view = new View(document.getElementById("mag-editor-view"));
            M.loadThree().done(function (THREE) {
                self.view.init(THREE);
                if (self.cellData) self.showDesignCells();
                self.schedulePreview();
            }).fail(function () {
                self.error(gettext("The 3D view could not be loaded."));
            });
        };

        self.loadParameters = function () {
            if (!self.loginState.isUser()) return;
            api.parameters().done(function (response) {
                self.sizes = response.sizes;
                self.gauge = response.gauge;
                self.needleOd = response.needle_od;
                self.slicerReady(!!response.slicer_ready);
                self.maxModelBytes = response.max_model_bytes || 0;
                if (!self.fields().length) {
                    self.makeFields(response.parameters, response.shown, response.choice_text);
                    self.watchUp();
                    self.restoreSession();
                }
                if (!self.drawFields().length) self.makeDrawFields(response.draw_fit, response.test_pictures);
                if (response.job) self.applyJob(response.job);
            });
            self.refreshModels();
            self.refreshProcessed();
            self.refreshDesigns();
        };

        self.onStartupComplete = self.loadParameters;
        self.onUserLoggedIn = self.loadParameters;
        self.onAfterTabChange = function (current) {
            // Bootstrap's tab content scrolls (overflow: auto), which would keep the view from
            // staying in sight: let it overflow while this tab is shown
            $("#tabs_content").toggleClass("mag-sticky-host", current === "#tab_plugin_magnetophoretic");
            $("#mag-workspace-top").css("top", navbarCover() + "px");
            if (current === "#tab_plugin_magnetophoretic") {
                self.start();
                setTimeout(function () { if (self.view) self.view.resize(); }, 50);
            }
        };
        self.onEventUpdatedFiles = function () {
            self.refreshModels();
            self.refreshProcessed();
        };
        self.onAfterBinding = function () {
            // the view follows its box when the user drags its corner
            var box = document.getElementById("mag-editor-view");
            if (box && window.ResizeObserver) {
                new ResizeObserver(function () { if (self.view) self.view.resize(); }).observe(box);
            }
        };
        self.onEventSlicingFailed = function (payload) {
            if (payload && self.expectedGcode && payload.gcode === self.expectedGcode) {
                self.sliceState("");
                self.error(payload.reason || "slicing failed");
            }
        };
        self.onEventSlicingDone = function (payload) {
            if (payload && self.expectedGcode && payload.gcode === self.expectedGcode) {
                self.sliceState(self.msg("processing"));
                // the server says "processed" once the file and its plan are stored; look once
                // more later in case that message was missed (a reconnecting socket)
                setTimeout(function () { self.checkProcessed(3); }, 10000);
            }
        };
        self.checkProcessed = function (tries) {
            tries = tries === undefined ? 30 : tries;
            var path = self.expectedGcode;
            if (!path) return;
            api.plan(path).done(function () {
                self.processedPath(path);
                self.sliceState(self.msg("ready"));
                self.refreshProcessed();
                self.planPath(path);
            }).fail(function () {
                if (tries > 0) setTimeout(function () { self.checkProcessed(tries - 1); }, 2000);
            });
        };
        self.onDataUpdaterPluginMessage = function (plugin, data) {
            if (plugin !== "magnetophoretic") return;
            if (data.type === "editor_job") self.applyJob(data.job);
            if (data.type === "designs") self.refreshDesigns();
            if (data.type === "processed" && self.expectedGcode && data.path === self.expectedGcode) {
                self.checkProcessed();
            }
        };
    }

    OCTOPRINT_VIEWMODELS.push({
        construct: MagnetophoreticEditorViewModel,
        dependencies: ["loginStateViewModel", "printerStateViewModel", "accessViewModel"],
        elements: ["#magnetophoretic_editor"]
    });
});
