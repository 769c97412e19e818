/*
 * Magnetophoretic editor: the injection plan of a processed file. `addPlan(self)` adds the plan's
 * state to the editor's view model (the file, the block picked, its text, the cells it lights up);
 * the chart is a knockout binding on a <canvas>: data-bind="magPlanChart: {plan: plan, index:
 * planIndex}", one bar per block at its layer, as high as its number of cells, the picked one blue.
 */
(function () {
    function draw(canvas, plan, pick) {
        var ctx = canvas.getContext("2d"), w = canvas.width, h = canvas.height;
        ctx.clearRect(0, 0, w, h);
        var blocks = plan ? plan.plan : [];
        if (!blocks.length) return;
        var last = blocks[blocks.length - 1][0] + 1, most = 1, i;
        for (i = 0; i < blocks.length; i++) most = Math.max(most, blocks[i][1].length);
        ctx.fillStyle = "#eef0f3";
        ctx.fillRect(0, 0, w, h - 14);
        for (i = 0; i < blocks.length; i++) {
            var x = 4 + (w - 8) * blocks[i][0] / last, bar = (h - 20) * blocks[i][1].length / most;
            ctx.fillStyle = i === pick ? "#1f6fd6" : "#2e9b4f";
            ctx.fillRect(x - 1, h - 14 - bar, i === pick ? 3 : 2, bar);
        }
        ctx.fillStyle = "#555";
        ctx.font = "11px sans-serif";
        ctx.fillText("0", 2, h - 2);
        ctx.fillText(String(last), w - 24, h - 2);
    }

    function addPlan(self) {
        var M = window.MagnetophoreticEditor, format = M.format, api = M.api;
        self.planBlocks = ko.pureComputed(function () {
            var p = self.plan();
            return p ? p.plan : [];
        });
        self.planText = ko.pureComputed(function () {
            var p = self.plan(), blocks = self.planBlocks(), i = parseInt(self.planIndex(), 10) || 0;
            if (!p || !blocks.length) return "";
            var b = blocks[Math.min(i, blocks.length - 1)], t = p.totals || {};
            var text = format(self.msg("afterlayer"), {layer: b[0], cells: b[1].length, ids: b[1].join(", ")}) +
                " — " + format(self.msg("plantotal"), {blocks: t.blocks, cells: t.cells_injected,
                                                       ml: (t.liquid_ml || 0).toFixed(2),
                                                       minutes: Math.round((t.added_time_s || 0) / 60)});
            var paper = p.strategies && p.strategies.fewest_stops && p.strategies.highest;
            if (paper) {  // planned with fewest_stops: what the paper's rule would have cost
                text += " " + format(self.msg("paperrule"), {blocks: paper.blocks,
                                                             minutes: Math.round(paper.added_time_s / 60),
                                                             ml: paper.purge_ml.toFixed(2)});
            }
            return text;
        });
        /* The cells of the stop picked, for the view's legend. */
        self.planStopCells = ko.pureComputed(function () {
            var blocks = self.planBlocks(), i = parseInt(self.planIndex(), 10) || 0;
            return blocks.length ? blocks[Math.min(i, blocks.length - 1)][1].length : 0;
        });
        self.refreshProcessed = function () {
            api.processed().done(function (response) {
                var current = self.planPath();
                self.processedFiles(response.files);
                if (current) self.planPath(current);
            });
        };
        self.planPath.subscribe(function (path) {
            self.plan(null);
            if (!path) return;
            api.plan(path).done(function (response) {
                self.plan(response);
                self.planIndex(0);
            }).fail(function (xhr) { self.error(self.requestError(xhr)); });
        });
        self.planIndex.subscribe(function () { self.highlightPlan(); });
        self.highlightPlan = function () {
            var p = self.plan(), r = self.result();
            if (!p || !r || p.design !== r.design_id || !self.view || !self.view.ready || !self.cellData) return;
            var b = p.plan[Math.min(parseInt(self.planIndex(), 10) || 0, p.plan.length - 1)];
            var on = {};
            b[1].forEach(function (id) { on[id] = true; });
            var flags = self.cellIds.map(function (id) { return !!on[id]; });
            self.view.setCells(self.cellData.triangles, self.cellData.counts, self.cellData.status, flags);
            self.viewMode("plan");
        };
    }

    window.MagnetophoreticEditor = $.extend(window.MagnetophoreticEditor || {}, {addPlan: addPlan});

    ko.bindingHandlers.magPlanChart = {
        update: function (element, valueAccessor) {
            var value = valueAccessor();
            draw(element, ko.unwrap(value.plan), parseInt(ko.unwrap(value.index), 10) || 0);
        }
    };
})();
