/*
 * Magnetophoretic: the live print view. The processed print's injection state (pushed by the
 * server as plugin message "print"; fetched once when a page opens) in the sidebar, a line in the
 * navbar, the refill dialog, and the cells in 3D on the Magnetophoretic tab (filled, being filled,
 * pending; the current block's cells outlined; the layer reached as a plane).
 */
$(function () {
    var API = "plugin/magnetophoretic/print";

    function duration(seconds) {
        if (seconds === null || seconds === undefined || !isFinite(seconds)) return "–";
        seconds = Math.max(0, Math.round(seconds));
        if (seconds < 60) return seconds + " s";
        var minutes = Math.round(seconds / 60);
        if (minutes < 60) return minutes + " min";
        var hours = Math.floor(minutes / 60), rest = minutes % 60;
        return hours + " h " + (rest < 10 ? "0" : "") + rest + " min";
    }

    function ml(value) {
        return value === null || value === undefined ? "–" : Number(value).toFixed(2) + " ml";
    }

    function MagnetophoreticPrintViewModel(parameters) {
        var self = this;
        var format = function (text, values) { return window.MagnetophoreticEditor.format(text, values); };
        self.loginState = parameters[0];
        self.state = ko.observable(null);
        self.canRefill = ko.observable(false);
        self.received = 0;           // when the last state came (the time-to figures count down from it)
        self.now = ko.observable(Date.now());
        self.refillAmount = ko.observable("");
        self.refillError = ko.observable("");
        self.refillBusy = ko.observable(false);
        self.refillShownFor = null;
        self.plan = null;
        self.cells = null;           // {ids, triangles, counts} of the 3D view, or the injection points'
        self.viewNote = ko.observable("");
        self.view = null;
        self.painted = ko.observable(0);  // how often the view was painted (data-painted, for tests)

        self.active = ko.pureComputed(function () {
            var s = self.state();
            return !!s && !s.ended;
        });
        self.following = ko.pureComputed(function () { return !!self.state(); });
        /* Seconds until `item.in_s`, counted down since the state came. */
        self.left = function (item) {
            if (!item || item.in_s === null || item.in_s === undefined) return null;
            var s = self.state();
            var gone = s && !s.paused && !s.ended ? (self.now() - self.received) / 1000 : 0;
            return Math.max(0, item.in_s - gone);
        };

        var REASONS = {
            refill: gettext("for the syringe refill"),
            confirm: gettext("before the first injection"),
            needle: gettext("the needle was down at the start"),
            refused: gettext("the printer refused a move"),
            user: ""
        };
        self.headline = ko.pureComputed(function () {
            var s = self.state();
            if (!s) return "";
            var text, b = {block: s.block, blocks: s.blocks, layer: s.layer};
            switch (s.phase) {
                case "reading": text = gettext("Reading the print file…"); break;
                case "unknown": text = gettext("This print cannot be followed:") + " " + (s.error || ""); break;
                case "plastic": text = s.layer === null || s.layer === undefined ? gettext("Printing plastic")
                    : format(gettext("Printing plastic, layer {layer}"), b); break;
                case "to_dump": text = format(gettext("Block {block} of {blocks}: to the dump area"), b); break;
                case "refill": text = format(s.waiting ? gettext("Block {block} of {blocks}: waiting for the syringe refill")
                                                       : gettext("Block {block} of {blocks}: parking for the syringe refill"), b); break;
                case "purging": text = format(gettext("Block {block} of {blocks}: purging"), b); break;
                case "injecting": text = format(gettext("Block {block} of {blocks}: injecting cell {k} of {of} (cell {id})"),
                                                $.extend(b, s.cell)); break;
                case "wiping": text = format(gettext("Block {block} of {blocks}: wiping the nozzle"), b); break;
                case "done": text = format(gettext("Done: {done} of {cells} cells filled"), {done: s.cells_done, cells: s.cells}); break;
                case "cancelled": text = gettext("Cancelled"); break;
                case "failed": text = gettext("The print failed"); break;
                case "interrupted": text = gettext("Interrupted (OctoPrint stopped during the print)"); break;
                default: text = s.phase;
            }
            if (s.paused) text += " — " + gettext("paused") + (REASONS[s.paused] ? " " + REASONS[s.paused] : "");
            return text;
        });
        self.unfilledText = ko.pureComputed(function () {
            var s = self.state();
            if (!s || !s.unfilled || !s.unfilled.length) return "";
            var shown = s.unfilled.slice(0, 40).join(", ") + (s.unfilled.length > 40 ? ", …" : "");
            return format(gettext("{n} cells left unfilled: {ids}"), {n: s.unfilled.length, ids: shown});
        });
        self.syringePercent = ko.pureComputed(function () {
            var s = self.state();
            if (!s || !s.capacity_ml) return 0;
            return Math.max(0, Math.min(100, 100 * s.syringe_ml / s.capacity_ml));
        });
        self.syringeLow = ko.pureComputed(function () {
            var s = self.state();
            return !!s && s.reserve_ml !== undefined && s.syringe_ml <= (s.reserve_ml || 0) + 0.5;
        });
        self.syringeText = ko.pureComputed(function () {
            var s = self.state();
            if (!s || s.syringe_ml === undefined) return "";
            return format(gettext("{left} of {capacity} in the syringe; {used} used"),
                          {left: ml(s.syringe_ml), capacity: ml(s.capacity_ml), used: ml(s.liquid_used_ml)});
        });
        self.blocksText = ko.pureComputed(function () {
            var s = self.state();
            return s && s.blocks !== undefined ? s.blocks_done + " / " + s.blocks : "";
        });
        self.cellsText = ko.pureComputed(function () {
            var s = self.state();
            return s && s.cells !== undefined ? s.cells_done + " / " + s.cells : "";
        });
        self.nextBlockText = ko.pureComputed(function () {
            var s = self.state();
            if (!s || !s.next_block) return gettext("none");
            return format(gettext("{number} after layer {layer}, in {time}"),
                          {number: s.next_block.number, layer: s.next_block.layer, time: duration(self.left(s.next_block))});
        });
        self.nextRefillText = ko.pureComputed(function () {
            var s = self.state();
            if (!s || !s.next_refill) return gettext("none");
            return format(gettext("before block {block}, in {time}"),
                          {block: s.next_refill.block, time: duration(self.left(s.next_refill))});
        });
        self.addedText = ko.pureComputed(function () {
            var s = self.state();
            return s && s.blocks_left_s !== undefined ? duration(s.blocks_left_s) : "";
        });
        self.navText = ko.pureComputed(function () {
            var s = self.state();
            if (!s || s.ended || s.blocks === undefined) return "";
            var values = {block: s.block, done: s.blocks_done, blocks: s.blocks, cells: s.cells_done, all: s.cells,
                          ml: ml(s.syringe_ml)};
            var text = format(s.block ? gettext("Block {block}/{blocks} · {cells}/{all} cells · {ml}")
                                      : gettext("{done}/{blocks} blocks · {cells}/{all} cells · {ml}"), values);
            if (s.phase === "refill") text += " · " + gettext("refill");
            else if (s.next_block) text += " · " + gettext("next") + " " + duration(self.left(s.next_block));
            return text;
        });

        /* The navbar entry: the print's figures while one runs, else the way to the tab (which
         * OctoPrint folds into its overflow menu on narrower screens). */
        self.navLabel = ko.pureComputed(function () {
            return self.navText() || gettext("Magnetophoretic");
        });
        self.navTitle = ko.pureComputed(function () {
            return self.navText() ? gettext("Injection progress of the print") : gettext("Open the Magnetophoretic tab: design, print, draw");
        });

        // -- the refill dialog
        self.refillText = ko.pureComputed(function () {
            var s = self.state();
            if (!s || !s.next_refill) return "";
            var text = format(gettext("Load the syringe to {capacity} (the blocks up to the next refill need {need}). " +
                                      "The head is parked at X{x} Y{y}, the needle is up."),
                              {capacity: ml(s.next_refill.load_ml), need: ml(s.next_refill.need_ml),
                               x: s.park[0], y: s.park[1]});
            if (s.refill_command !== "@pause") {
                text += " " + format(gettext("The printer waits for its button ({command}): press it once the syringe is loaded."),
                                     {command: s.refill_command});
            }
            return text;
        });
        self.refillDisabledWhy = ko.pureComputed(function () {
            if (!self.canRefill()) return gettext("You may not resume prints.");
            return self.refillBusy() ? gettext("Saving…") : "";
        });
        self.showRefill = function (s) {
            var waiting = s && !s.ended && s.phase === "refill" && (s.waiting || s.paused === "refill");
            var modal = $("#magnetophoretic_refill_modal");
            if (waiting && self.refillShownFor !== s.block) {
                self.refillShownFor = s.block;
                self.refillAmount(s.next_refill && s.next_refill.load_ml !== null ? String(s.next_refill.load_ml) : "");
                self.refillError("");
                modal.modal("show");
            } else if (!waiting && self.refillShownFor !== null) {
                self.refillShownFor = null;
                modal.modal("hide");
            }
        };
        self.submitRefill = function () {
            var amount = parseFloat(String(self.refillAmount()).replace(",", "."));
            self.refillError("");
            self.refillBusy(true);
            OctoPrint.postJson(API, {action: "refill", loaded_ml: isFinite(amount) ? amount : String(self.refillAmount())})
                .done(function (reply) {
                    if (reply.short) {
                        new PNotify({title: gettext("Magnetophoretic"), type: "notice", text_escape: true,
                                     text: format(gettext("{loaded} loaded: less than the {need} the next blocks need. Watch the level."),
                                                  {loaded: ml(reply.loaded_ml), need: ml(reply.need_ml)})});
                    }
                    $("#magnetophoretic_refill_modal").modal("hide");
                })
                .fail(function (xhr) {
                    self.refillError((xhr.responseJSON && xhr.responseJSON.error) || xhr.statusText);
                })
                .always(function () { self.refillBusy(false); });
        };

        // -- the cells in 3D (the Magnetophoretic tab)
        var COLOURS = {filled: 0x2b2b2b, filling: 0x1f6fd6, pending: 0xdfe2e6, unfilled: 0xd9342b};
        self.order = function () {
            var out = [];
            (self.plan ? self.plan.blocks : []).forEach(function (b) { b.cells.forEach(function (c) { out.push(c[0]); }); });
            return out;
        };
        /* Each cell's state by id: the first cells_done cells (in print order) are filled. */
        self.cellStates = function () {
            var s = self.state(), order = self.order(), out = {};
            var done = s && s.cells_done !== undefined ? s.cells_done : 0;
            order.forEach(function (id, i) {
                out[id] = i < done ? "filled" : (s && s.ended && s.ended !== "done" ? "unfilled" : "pending");
            });
            if (s && s.cell && !s.ended) out[s.cell.id] = "filling";
            return out;
        };
        self.counts = ko.pureComputed(function () {
            var s = self.state(), c = {filled: 0, filling: 0, pending: 0, unfilled: 0};
            if (!s || s.cells === undefined) return c;
            c.filled = s.cells_done;
            c.filling = s.cell && !s.ended ? 1 : 0;
            var rest = s.cells - c.filled - c.filling;
            if (s.ended && s.ended !== "done") c.unfilled = rest; else c.pending = rest;
            return c;
        });
        self.ensureView = function () {
            var element = document.getElementById("mag-print-view");
            if (!element || !self.state() || self.state().blocks === undefined) return;
            var M = window.MagnetophoreticEditor;
            if (!self.view) {
                self.view = new M.View(element);
                M.loadThree().done(function (THREE) {
                    self.view.init(THREE);
                    self.loadPlan();
                });
                return;
            }
            if (self.view.ready) self.loadPlan();
        };
        self.loadPlan = function () {
            var s = self.state();
            if (!s) return;
            if (self.plan && self.plan.file === s.file) return self.paint();
            OctoPrint.get(API + "/plan").done(function (plan) {
                self.plan = plan;
                self.cells = null;
                self.loadCells();
            });
        };
        self.loadCells = function () {
            OctoPrint.get(API + "/cells")
                .done(function (reply, status, xhr) {
                    if (xhr.status === 202) {
                        self.viewNote(gettext("making the cells' shapes…"));
                        return;  // "print_cells" comes when they are made
                    }
                    self.cells = reply.cells ? self.fromServer(reply.cells) : self.fromPoints();
                    self.viewNote(reply.cells ? "" : gettext("the design is not stored here: each cell shown at its injection point"));
                    self.frame();
                    self.paint();
                })
                .fail(function () {
                    self.cells = self.fromPoints();
                    self.frame();
                    self.paint();
                });
        };
        self.fromServer = function (cells) {
            var M = window.MagnetophoreticEditor;
            return {ids: cells.ids, triangles: M.decode(cells.triangles, Float32Array), counts: cells.counts};
        };
        /* A 2 mm cube at each cell's injection point (a file whose design is not stored here). */
        self.fromPoints = function () {
            var ids = [], tris = [], counts = [], h = 1.0;
            var corners = [[-h, -h, -h], [h, -h, -h], [h, h, -h], [-h, h, -h], [-h, -h, h], [h, -h, h], [h, h, h], [-h, h, h]];
            var faces = [[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5],
                         [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]];
            (self.plan ? self.plan.blocks : []).forEach(function (b) {
                b.cells.forEach(function (c) {
                    ids.push(c[0]);
                    faces.forEach(function (f) {
                        f.forEach(function (k) {
                            tris.push(c[1] + corners[k][0], c[2] + corners[k][1], c[3] + corners[k][2] + h);
                        });
                    });
                    counts.push(36);
                });
            });
            return {ids: ids, triangles: new Float32Array(tris), counts: counts};
        };
        self.boxes = function () {
            var c = self.cells, out = {}, start = 0;
            for (var i = 0; i < c.ids.length; i++) {
                var lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
                for (var k = start; k < start + c.counts[i]; k++) {
                    for (var a = 0; a < 3; a++) {
                        lo[a] = Math.min(lo[a], c.triangles[3 * k + a]);
                        hi[a] = Math.max(hi[a], c.triangles[3 * k + a]);
                    }
                }
                out[c.ids[i]] = [lo, hi];
                start += c.counts[i];
            }
            return out;
        };
        self.frame = function () {
            if (!self.cells || !self.view || !self.view.ready || !self.cells.triangles.length) return;
            var t = self.cells.triangles, lo = [Infinity, Infinity, 0], hi = [-Infinity, -Infinity, -Infinity];
            for (var i = 0; i < t.length; i += 3) {
                for (var a = 0; a < 3; a++) {
                    lo[a] = Math.min(lo[a], t[i + a]);
                    hi[a] = Math.max(hi[a], t[i + a]);
                }
            }
            self.bounds = [lo, hi];
            self.cellBoxes = self.boxes();
            self.view.frame(self.bounds);
        };
        self.paint = function () {
            var view = self.view, s = self.state();
            if (!view || !view.ready || !self.cells || !s) return;
            var states = self.cellStates();
            var status = self.cells.ids.map(function (id) { return states[id] || "pending"; });
            view.setCells(self.cells.triangles, self.cells.counts, status, null, COLOURS);
            var current = s.block && !s.ended && self.plan.blocks[s.block - 1];
            view.setBoxes(current ? current.cells.map(function (c) { return self.cellBoxes[c[0]]; })
                .filter(function (b) { return !!b; }) : []);
            view.setPlane(s.z, self.bounds);
            self.painted(self.painted() + 1);
        };

        // -- the state
        self.apply = function (state) {
            var before = self.state();
            self.received = Date.now();
            self.state(state);
            self.showRefill(state);
            if (state && self.view && (!before || before.file !== state.file)) self.plan = null;
            if (self.view) self.ensureView();
        };
        self.request = function () {
            if (!self.loginState.isUser()) return;
            OctoPrint.get(API).done(function (reply) {
                self.canRefill(!!(reply.permissions && reply.permissions.refill));
                self.apply(reply.state);
            });
        };
        self.onBeforeBinding = function () {
            self.request();
            setInterval(function () { if (self.active()) self.now(Date.now()); }, 1000);
        };
        self.onUserLoggedIn = self.request;
        // the push socket came back (the server restarted, the network dropped): what was missed
        self.onDataUpdaterReconnect = self.request;
        self.onServerReconnect = self.request;
        self.onAfterTabChange = function (current) {
            if (current === "#tab_plugin_magnetophoretic") self.ensureView();
        };
        self.showIn3d = function () {
            $('a[href="#tab_plugin_magnetophoretic"]').tab("show");
        };
        self.onDataUpdaterPluginMessage = function (plugin, data) {
            if (plugin !== "magnetophoretic") return;
            if (data.type === "print") {
                self.apply(data.state);
            } else if (data.type === "print_cells" && self.view) {
                self.loadCells();
            }
        };
    }

    OCTOPRINT_VIEWMODELS.push({
        construct: MagnetophoreticPrintViewModel,
        dependencies: ["loginStateViewModel"],
        elements: ["#magnetophoretic_print", "#navbar_plugin_magnetophoretic", "#magnetophoretic_refill_modal",
                   "#magnetophoretic_print_view"]
    });
});
