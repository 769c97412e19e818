/*
 * Magnetophoretic editor: the Draw step. A picture (a test picture or an uploaded one) fit onto
 * the cells of a printed design (or a line of text); the preview colours each cell as it will be after the magnet's
 * drawing (dark, light, out of reach) and shows the magnet's path; "Draw now" stores the drawing
 * beside the print and starts it (the part is still on the bed), "Attach to the print" stores the
 * print followed by the drawing and selects it. `addDraw(self)` adds this to the editor's model.
 */
(function () {
    var URL = "plugin/magnetophoretic/draw";

    function addDraw(self) {
        var M = window.MagnetophoreticEditor, format = M.format, decode = M.decode;
        var timer = null, sequence = 0, cache = {};

        self.drawPath = ko.observable();
        self.drawPicture = ko.observable("checkerboard");
        self.drawPictures = ko.observableArray([]);
        self.drawFile = ko.observable(null);
        self.drawWords = ko.observable("");  // the text picked as the picture
        self.drawFields = ko.observableArray([]);
        self.drawReport = ko.observable(null);
        self.drawBusy = ko.observable(false);
        self.drawError = ko.observable("");
        self.drawStored = ko.observable("");
        self.drawKey = ko.observable("");  // the picture the report is of (the tests wait for it)

        self.canDraw = ko.pureComputed(function () {
            self.loginState.currentUser();
            var picture = self.drawPicture();
            return !!self.drawPath() && self.perm("FILES_UPLOAD") && (picture !== "upload" || !!self.drawFile()) &&
                (picture !== "text" || !!$.trim(self.drawWords()));
        });
        self.canDrawNow = ko.pureComputed(function () {
            return self.canDraw() && !!self.drawReport() && self.printerState.isOperational() &&
                !self.printerState.isPrinting() && self.perm("PRINT");
        });
        self.drawCount = function (state) {
            var r = self.drawReport();
            return r ? r.pixels.filter(function (p) { return p[1] === state; }).length : 0;
        };
        self.drawText = ko.pureComputed(function () {
            var r = self.drawReport();
            if (!r) return "";
            var text = format(gettext("{dark} of {cells} cells turn dark; the magnet reaches {reachable}. About {minutes} min."),
                              {dark: r.drawn, cells: r.cells, reachable: r.reachable,
                               minutes: Math.max(1, Math.round(r.seconds / 60))});
            if (r.dark_unreachable) {
                text += " " + format(gettext("{n} dark cells of the picture cannot be reached."), {n: r.dark_unreachable});
            }
            return text;
        });
        /* A picture needs enough cells to be seen: about 5 x 7 per letter of a text, the test
         * pictures their own 7 x 7, any other picture at least 5 x 5. Fewer reachable cells than
         * that and the drawing will not be recognisable: said before anything is drawn. */
        self.drawTooFew = ko.pureComputed(function () {
            var r = self.drawReport(), picture = self.drawPicture();
            if (!r) return "";
            var letters = picture === "text" ? self.drawWords().replace(/\s+/g, "").length : 0;
            var need = picture === "text" ? 35 * Math.max(letters, 1) : (picture === "upload" ? 25 : 49);
            if (r.reachable >= need) return "";
            return format(picture === "text" ?
                gettext("Only {n} cells can show the picture; {letters} letters need about {need} (5 × 7 each) to be readable. Use fewer letters, smaller cells or a larger, flatter part of the model.") :
                gettext("Only {n} cells can show the picture; it needs about {need} to be recognisable. Use smaller cells or a larger, flatter part of the model."),
                {n: r.reachable, need: need, letters: letters});
        });
        /* Why cells are out of reach, most common first: "reason (count)". */
        self.drawWhy = ko.pureComputed(function () {
            var r = self.drawReport(), counts = {};
            if (!r) return "";
            r.unreachable.forEach(function (u) { counts[u.why] = (counts[u.why] || 0) + 1; });
            return Object.keys(counts).sort(function (a, b) { return counts[b] - counts[a]; }).map(function (why) {
                return why + " (" + counts[why] + ")";
            }).join("; ");
        });

        self.makeDrawFields = function (rows, pictures) {
            var names = {checkerboard: gettext("Checkerboard"), letter: gettext("Letter A"), gradient: gettext("Gradient")};
            self.drawPictures(pictures.map(function (p) {
                return {value: p, text: names[p] || p};
            }).concat([{value: "upload", text: gettext("My picture…")}, {value: "text", text: gettext("Text…")}]));
            self.drawFields(rows.map(function (p) {
                var f = self.makeField(p, {id: "mag-draw-", slider: "mag-draw-slider-", group: "mag-draw-field-"});
                f.value.subscribe(function () { self.scheduleDraw(); });
                return f;
            }));
        };

        function fit() {
            var out = {};
            self.drawFields().forEach(function (f) {
                out[f.key] = f.kind === "number" ? f.value() : !!f.value();
            });
            return out;
        }

        /* One /draw request: JSON for a test picture, a form with the file for an uploaded one. */
        function send(extra) {
            var data = $.extend({path: self.drawPath()}, fit(), extra);
            if (self.drawPicture() === "upload") {
                data.picture = self.drawFile();
                return OctoPrint.postForm(URL, data);
            }
            if (self.drawPicture() === "text") {
                data.text = self.drawWords();
                return OctoPrint.postJson(URL, data);
            }
            data.test_picture = self.drawPicture();
            return OctoPrint.postJson(URL, data);
        }

        var MAX_PICTURE = 20 * 1024 * 1024;  // api.MAX_PICTURE: larger pictures are refused
        self.pickDrawFile = function (model, event) {
            var files = event.target.files, file = files && files.length ? files[0] : null;
            if (file && file.size > MAX_PICTURE) {  // said here, not after minutes of uploading
                self.drawFile(null);
                self.drawError(gettext("The picture is larger than 20 MB: pick a smaller one."));
                return;
            }
            self.drawFile(file);
            if (self.drawFile()) self.drawPicture("upload");
            self.scheduleDraw();
        };

        self.scheduleDraw = function () {
            if (timer) clearTimeout(timer);
            self.drawStored("");
            timer = setTimeout(self.previewDrawing, 400);
        };

        self.previewDrawing = function () {
            timer = null;
            if (!self.canDraw()) return;
            var mine = ++sequence, path = self.drawPath();
            var picture = self.drawPicture();
            var key = picture === "upload" ? "upload:" + self.drawFile().name :
                picture === "text" ? "text:" + self.drawWords() : picture;
            self.drawBusy(true);
            send({preview: true, cells: !cache[path]}).done(function (reply) {
                if (mine !== sequence) return;
                self.drawError("");
                if (reply.triangles) {
                    cache[path] = {design: reply.design, triangles: decode(reply.triangles, Float32Array),
                                   counts: reply.counts};
                }
                self.drawReport(reply.report);
                self.drawKey(key);
                self.showDrawing(reply);
            }).fail(function (xhr) {
                if (mine !== sequence) return;
                if (xhr.status === 429) {  // the engine is busy with another file: ask again
                    timer = setTimeout(self.previewDrawing, 1000);
                    return;
                }
                self.drawReport(null);
                self.drawKey(key);
                self.drawError(self.requestError(xhr));
            }).always(function () {
                if (mine === sequence) self.drawBusy(false);
            });
        };

        /* The cells coloured by what the drawing makes of them, and the magnet's path. */
        self.showDrawing = function (reply) {
            var view = self.view, r = self.result(), report = reply.report;
            if (!view || !view.ready) return;
            var state = {};
            report.pixels.forEach(function (p) { state[p[0]] = p[1]; });
            var shift = [0, 0, 0], triangles, counts, ids;
            if (r && self.cellData && reply.design === r.design_id) {
                // the editor's design: its cells are in the model's frame, beside the model
                triangles = self.cellData.triangles;
                counts = self.cellData.counts;
                ids = self.cellIds;
                shift = (r.summary && r.summary.shift) || shift;
            } else {
                var cells = cache[reply.path];
                if (!cells || cells.design !== reply.design) {  // the file's design changed: fetch its cells
                    delete cache[reply.path];
                    return self.scheduleDraw();
                }
                triangles = cells.triangles;
                counts = cells.counts;
                ids = report.pixels.map(function (p) { return p[0]; });
                view.clear("model");
                view.frame(bounds(triangles));
            }
            view.setCells(triangles, counts, ids.map(function (id) { return state[id] || "light"; }));
            var path = new Float32Array(report.path.length * 3);
            report.path.forEach(function (p, i) {
                path.set([p[0] - shift[0], p[1] - shift[1], p[2] - shift[2]], 3 * i);
            });
            view.setPath(path);
            self.viewMode("draw");
            self.viewNote(gettext("drawing") + ": " + report.drawn + " / " + report.cells);
        };

        function bounds(flat) {
            var lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
            for (var i = 0; i < flat.length; i++) {
                lo[i % 3] = Math.min(lo[i % 3], flat[i]);
                hi[i % 3] = Math.max(hi[i % 3], flat[i]);
            }
            return flat.length ? [lo, hi] : [[0, 0, 0], [1, 1, 1]];
        }

        /* Store the drawing (`append`: after the print, as one file); `start`: print it now. */
        self.storeDrawing = function (append, start) {
            self.drawError("");
            self.drawBusy(true);
            send({append: append}).done(function (reply) {
                self.drawStored(reply.path);
                self.drawReport(reply.report);
                OctoPrint.files.select("local", reply.path, !!start).fail(function (xhr) {
                    self.drawError(self.requestError(xhr));
                });
            }).fail(function (xhr) {
                self.drawError(self.requestError(xhr));
            }).always(function () { self.drawBusy(false); });
        };
        /* The head moves over the part with no print around it: what must be true is asked first. */
        self.drawNow = function () { $("#mag-draw-confirm").modal("show"); };
        self.confirmDrawNow = function () {
            $("#mag-draw-confirm").modal("hide");
            self.storeDrawing(false, true);
        };
        self.attachDrawing = function () { self.storeDrawing(true, false); };

        self.drawPath.subscribe(self.scheduleDraw);
        self.drawPicture.subscribe(self.scheduleDraw);
        self.drawWords.subscribe(self.scheduleDraw);
        // a file just processed, or picked for its plan, is the one to draw on unless another is
        self.planPath.subscribe(function (path) { if (path && !self.drawPath()) self.drawPath(path); });
    }

    window.MagnetophoreticEditor = $.extend(window.MagnetophoreticEditor || {}, {addDraw: addDraw});

    /* The Draw step's two thumbnails on a <canvas>: data-bind="magDrawThumb: {report: drawReport,
     * what: 'picture' | 'cells'}": the picture where it lies over the cells (the report's darkness
     * image over its box), or each cell at its place in that box, coloured as the view colours it. */
    var STATE_COLOURS = {dark: "#222222", light: "#e6e8eb", unreachable_dark: "#d9342b", unreachable: "#e0a100"};
    ko.bindingHandlers.magDrawThumb = {
        update: function (canvas, valueAccessor) {
            var value = valueAccessor(), r = ko.unwrap(value.report), ctx = canvas.getContext("2d");
            ctx.clearRect(0, 0, canvas.width, canvas.height);
            if (!r || !r.picture || !r.box) return;
            var pic = r.picture, scale = Math.min(canvas.width / pic.width, canvas.height / pic.height);
            var w = pic.width * scale, h = pic.height * scale, x0 = (canvas.width - w) / 2, y0 = (canvas.height - h) / 2;
            ctx.fillStyle = "#ffffff";
            ctx.fillRect(x0, y0, w, h);
            ctx.strokeStyle = "#bbbbbb";
            ctx.strokeRect(x0 + 0.5, y0 + 0.5, w - 1, h - 1);
            if (value.what === "picture") {
                var raw = atob(pic.data), image = ctx.createImageData(pic.width, pic.height);
                for (var i = 0; i < raw.length; i++) {
                    var g = 255 - raw.charCodeAt(i);
                    image.data.set([g, g, g, 255], 4 * i);
                }
                var tmp = document.createElement("canvas");
                tmp.width = pic.width;
                tmp.height = pic.height;
                tmp.getContext("2d").putImageData(image, 0, 0);
                ctx.imageSmoothingEnabled = false;
                ctx.drawImage(tmp, x0, y0, w, h);
                return;
            }
            var u0 = r.box[0], v0 = r.box[1], u1 = r.box[2], v1 = r.box[3];
            var dot = Math.max(2, 0.42 * w / Math.max(4, Math.sqrt(r.cells) * 1.6));
            r.pixels.forEach(function (p, k) {
                var uv = r.uv[k];
                if (!uv || p[2] === "faces away") return;  // the cells facing away are not in the picture
                var x = x0 + (uv[0] - u0) / (u1 - u0) * w, y = y0 + (v1 - uv[1]) / (v1 - v0) * h;
                if (x < x0 - dot || x > x0 + w + dot || y < y0 - dot || y > y0 + h + dot) return;
                ctx.beginPath();
                ctx.arc(x, y, dot, 0, 2 * Math.PI);
                ctx.fillStyle = STATE_COLOURS[p[1]] || "#999999";
                ctx.fill();
            });
        }
    };
})();
