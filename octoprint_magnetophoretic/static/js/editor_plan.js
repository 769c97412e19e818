/*
 * Magnetophoretic editor: the injection plan of a processed file as a bar chart, a knockout
 * binding on a <canvas>: data-bind="magPlanChart: {plan: plan, index: planIndex}". One bar per
 * block at its layer, as high as its number of cells; the picked block is drawn in blue.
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

    ko.bindingHandlers.magPlanChart = {
        update: function (element, valueAccessor) {
            var value = valueAccessor();
            draw(element, ko.unwrap(value.plan), parseInt(ko.unwrap(value.index), 10) || 0);
        }
    };
})();
