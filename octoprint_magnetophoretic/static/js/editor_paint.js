/*
 * Magnetophoretic editor: painting regions on the model in the 3D view (a brush of a radius in mm
 * on the surface, a lasso on the screen), kept per triangle of the loaded model in PrusaSlicer's
 * TriangleSelector encoding (geometry/paint.py reads the same): a triangle a brush edge crosses is
 * split in four by its edges' midpoints, as often as needed, so a big triangle is painted in part.
 * Added to the editor's view model by `addPainting(self)`; the painting is one of its parameters
 * (`paint`), so undo, redo, the saved state and the requests carry it.
 */
(function () {
    var M = window.MagnetophoreticEditor;
    var format = function (text, values) { return M.format(text, values); };
    /* The regions' colours (0: unpainted, not drawn), as the legend and the region table show them. */
    var REGION_COLOURS = ["#c9ccd1", "#1f77b4", "#ff7f0e", "#9467bd", "#17becf"];
    var REGIONS = 4;
    var MAX_DEPTH = 8;        // splits below a triangle (the server takes 12)
    var LASSO_PX = 6;         // a lasso splits a triangle bigger than this on the screen

    /* -- the encoding: a node is a region number (the whole triangle) or [4 children] in
     * TriangleSelector's order (corner at vertex 0, corner at 1, corner at 2, the middle) */
    function nibbles(node, out) {
        if (typeof node === "number") {
            if (node < 3) out.push(node << 2);
            else out.push(12, node - 3);
            return out;
        }
        out.push(3);  // three sides split, special side 0
        for (var i = 3; i >= 0; i--) nibbles(node[i], out);  // children stored last first
        return out;
    }
    function encode(node) {
        var n = nibbles(node, []), text = "";
        for (var i = n.length - 1; i >= 0; i--) text += n[i].toString(16).toUpperCase();
        return text;
    }
    /* A code back into a node; a split this editor does not make (2 or 3 pieces, from another
     * program) becomes its first leaf's region, whole. */
    function decodeCode(code) {
        var n = [], i;
        for (i = code.length - 1; i >= 0; i--) n.push(parseInt(code[i], 16));
        var at = 0;
        function read() {
            if (at >= n.length) throw new Error("short code");
            var nib = n[at++], splits = nib & 3;
            if (!splits) {
                if ((nib & 12) === 12) return n[at++] + 3;
                return nib >> 2;
            }
            var kids = [];
            for (var k = 0; k <= splits; k++) kids.unshift(read());
            if (splits !== 3) return first(kids);
            return kids;
        }
        function first(node) { return typeof node === "number" ? node : first(node[0]); }
        var node = read();
        return node;
    }
    function simplify(node) {
        if (typeof node === "number") return node;
        var kids = node.map(simplify);
        for (var i = 1; i < 4; i++) if (typeof kids[i] !== "number" || kids[i] !== kids[0]) return kids;
        return typeof kids[0] === "number" ? kids[0] : kids;
    }

    function mid(a, b) { return [(a[0] + b[0]) / 2, (a[1] + b[1]) / 2, (a[2] + b[2]) / 2]; }
    function children(a, b, c) {
        var ab = mid(a, b), bc = mid(b, c), ac = mid(a, c);
        return [[a, ab, ac], [ab, b, bc], [bc, c, ac], [ab, bc, ac]];
    }

    /* `node` of the triangle (a, b, c) painted with `region` where `test(a, b, c)` says: "all",
     * "none" or "some" (split while not `small(a, b, c)`, then the centre decides). */
    function paintNode(node, a, b, c, depth, region, test, small) {
        var t = test(a, b, c);
        if (t === "none") return node;
        if (t === "all") return region;
        var split = typeof node !== "number";
        if (!split && (depth >= MAX_DEPTH || small(a, b, c))) {
            return test.centre(a, b, c) ? region : node;
        }
        var kids = split ? node : [node, node, node, node], parts = children(a, b, c);
        var out = kids.map(function (kid, i) {
            return paintNode(kid, parts[i][0], parts[i][1], parts[i][2], depth + 1, region, test, small);
        });
        return simplify(out);
    }

    /* The leaves of `node` over (a, b, c): calls leaf(a, b, c, region). */
    function leaves(node, a, b, c, leaf) {
        if (typeof node === "number") return leaf(a, b, c, node);
        var parts = children(a, b, c);
        for (var i = 0; i < 4; i++) leaves(node[i], parts[i][0], parts[i][1], parts[i][2], leaf);
    }

    function Painter(editor) {
        var self = this, T = null, view = null, positions = null, indices = null, bvh = null;
        self.trees = {};   // face -> node (absent: unpainted)
        self.faces = 0;

        self.setModel = function (THREE, theView, pos, idx) {
            T = THREE;
            view = theView;
            positions = pos;
            indices = idx;
            self.faces = idx.length / 3;
            self.trees = {};
            bvh = new T.MeshBVH(view.model.geometry, {indirect: true});  // keeps the face numbers
            view.model.geometry.boundsTree = bvh;
            view.model.raycast = T.acceleratedRaycast;
            self.draw();
        };
        self.corner = function (f, k) {
            var v = indices[3 * f + k];
            return [positions[3 * v], positions[3 * v + 1], positions[3 * v + 2]];
        };
        /* No model on show (another is being loaded): nothing painted. */
        self.reset = function () {
            self.trees = {};
            self.faces = 0;
            if (view && view.ready) {
                view.clear("paint");
                view.clear("opening");
                view.render();
            }
        };
        self.paint = function () {
            if (!self.faces) return null;
            var codes = {}, any = false;
            for (var f in self.trees) {
                codes[f] = encode(self.trees[f]);
                any = true;
            }
            return any ? {faces: self.faces, codes: codes} : null;
        };
        self.load = function (paint) {
            self.trees = {};
            if (paint && paint.faces === self.faces && paint.codes) {
                for (var f in paint.codes) {
                    try {
                        var node = decodeCode(String(paint.codes[f]));
                        if (node !== 0) self.trees[f] = node;
                    } catch (e) { /* a broken code leaves that triangle unpainted */ }
                }
            }
            self.draw();
        };

        /* The painted triangles drawn over the model in their regions' colours. */
        self.draw = function () {
            if (!view || !view.ready) return;
            view.clear("paint");
            var pos = [], col = [], c = new T.Color(), colours = REGION_COLOURS.map(function (h) {
                return new T.Color(h);
            });
            Object.keys(self.trees).forEach(function (f) {
                leaves(self.trees[f], self.corner(f, 0), self.corner(f, 1), self.corner(f, 2), function (a, b, d, r) {
                    if (!r) return;
                    c.copy(colours[r] || colours[1]);
                    pos.push(a[0], a[1], a[2], b[0], b[1], b[2], d[0], d[1], d[2]);
                    col.push(c.r, c.g, c.b, c.r, c.g, c.b, c.r, c.g, c.b);
                });
            });
            if (pos.length) {
                var geometry = new T.BufferGeometry();
                geometry.setAttribute("position", new T.Float32BufferAttribute(pos, 3));
                geometry.setAttribute("color", new T.Float32BufferAttribute(col, 3));
                geometry.computeVertexNormals();
                view.paint = new T.Mesh(geometry, new T.MeshStandardMaterial({
                    vertexColors: true, roughness: 0.8, polygonOffset: true, polygonOffsetFactor: -1,
                    polygonOffsetUnits: -1}));
                view.paint.visible = editor.viewMode() === "preview";
                view.group.add(view.paint);
            }
            view.render();
        };

        /* The painting drawn at the next frame (a stroke's dabs come faster than frames). */
        var frame = null;
        self.drawSoon = function () {
            if (frame === null) frame = window.requestAnimationFrame(function () { frame = null; self.draw(); });
        };

        /* A brush dab of `radius` mm at `centre` (THREE.Vector3): every triangle within it painted. */
        self.dab = function (centre, radius, region) {
            var r2 = radius * radius, limit = Math.max(radius / 4, 0.25);
            var tri = new T.Triangle(), near = new T.Vector3(), p = new T.Vector3();
            var inside = function (q) {
                var dx = q[0] - centre.x, dy = q[1] - centre.y, dz = q[2] - centre.z;
                return dx * dx + dy * dy + dz * dz <= r2;
            };
            var test = function (a, b, c) {
                if (inside(a) && inside(b) && inside(c)) return "all";
                tri.a.fromArray(a); tri.b.fromArray(b); tri.c.fromArray(c);
                tri.closestPointToPoint(centre, near);
                return near.distanceToSquared(centre) <= r2 ? "some" : "none";
            };
            test.centre = function (a, b, c) {
                return inside([(a[0] + b[0] + c[0]) / 3, (a[1] + b[1] + c[1]) / 3, (a[2] + b[2] + c[2]) / 3]);
            };
            var q = new T.Vector3();
            var small = function (a, b, c) {
                var e = function (u, v) { return p.fromArray(u).distanceTo(q.fromArray(v)); };
                return Math.max(e(a, b), e(b, c), e(c, a)) <= limit;
            };
            var sphere = new T.Sphere(centre, radius), hit = [];
            bvh.shapecast({
                intersectsBounds: function (box) { return sphere.intersectsBox(box); },
                intersectsTriangle: function (t, index) {
                    if (t.closestPointToPoint(centre, near).distanceToSquared(centre) <= r2) hit.push(index);
                    return false;
                }
            });
            hit.forEach(function (f) { self.set(f, test, small, region); });
            return hit.length;
        };
        self.set = function (f, test, small, region) {
            var node = paintNode(self.trees[f] === undefined ? 0 : self.trees[f], self.corner(f, 0),
                                 self.corner(f, 1), self.corner(f, 2), 0, region, test, small);
            if (node === 0) delete self.trees[f];
            else self.trees[f] = node;
        };

        /* A lasso: the parts of triangles inside the screen polygon `points` ([[x, y]] in the
         * canvas's pixels) that the camera sees, or all of them, hidden or facing away, if `through`. */
        self.lasso = function (points, region, through) {
            var camera = view.camera, w = view.size[0], h = view.size[1], v = new T.Vector3();
            var project = function (q) {
                v.fromArray(q).project(camera);
                return [(v.x + 1) / 2 * w, (1 - v.y) / 2 * h];
            };
            var box = points.reduce(function (b, q) {
                return [Math.min(b[0], q[0]), Math.min(b[1], q[1]), Math.max(b[2], q[0]), Math.max(b[3], q[1])];
            }, [Infinity, Infinity, -Infinity, -Infinity]);
            var inPolygon = function (q) {
                if (q[0] < box[0] || q[0] > box[2] || q[1] < box[1] || q[1] > box[3]) return false;
                var odd = false;
                for (var i = 0, j = points.length - 1; i < points.length; j = i++) {
                    var a = points[i], b = points[j];
                    if ((a[1] > q[1]) !== (b[1] > q[1]) &&
                        q[0] < (b[0] - a[0]) * (q[1] - a[1]) / (b[1] - a[1]) + a[0]) odd = !odd;
                }
                return odd;
            };
            var eye = camera.position, ray = new T.Raycaster().ray, tip = new T.Vector3();  // (three.js's Ray, not bundled alone)
            /* Whether nothing of the model lies between the eye and the surface point q (a ray to
             * it hits nothing nearer, less a float32 model's rounding). */
            var seen = function (q) {
                tip.fromArray(q);
                ray.origin.copy(eye);
                ray.direction.subVectors(tip, eye);
                var d = ray.direction.length();
                if (!(d > 0)) return true;
                ray.direction.divideScalar(d);
                return !bvh.raycastFirst(ray, T.DoubleSide, 0, d - 0.02 - 1e-4 * d);
            };
            var inside = function (q) { return inPolygon(project(q)) && (through || seen(q)); };
            var test = function (a, b, c) {
                var n = [a, b, c].filter(inside).length;
                return n === 3 ? "all" : n === 0 && !test.centre(a, b, c) ? "none" : "some";
            };
            test.centre = function (a, b, c) {
                return inside([(a[0] + b[0] + c[0]) / 3, (a[1] + b[1] + c[1]) / 3, (a[2] + b[2] + c[2]) / 3]);
            };
            var small = function (a, b, c) {
                var pa = project(a), pb = project(b), pc = project(c);
                var e = function (u, q) { return Math.hypot(u[0] - q[0], u[1] - q[1]); };
                return Math.max(e(pa, pb), e(pb, pc), e(pc, pa)) <= LASSO_PX;
            };
            var n = new T.Vector3(), e1 = new T.Vector3(), e2 = new T.Vector3(), count = 0;
            for (var f = 0; f < self.faces; f++) {
                var a = self.corner(f, 0), b = self.corner(f, 1), c = self.corner(f, 2);
                if (!through) {
                    e1.set(b[0] - a[0], b[1] - a[1], b[2] - a[2]);
                    e2.set(c[0] - a[0], c[1] - a[1], c[2] - a[2]);
                    n.crossVectors(e1, e2);
                    if (n.x * (a[0] - eye.x) + n.y * (a[1] - eye.y) + n.z * (a[2] - eye.z) >= 0) continue;  // faces away
                }
                var pa = project(a), pb = project(b), pc = project(c);
                if (Math.max(pa[0], pb[0], pc[0]) < box[0] || Math.min(pa[0], pb[0], pc[0]) > box[2] ||
                    Math.max(pa[1], pb[1], pc[1]) < box[1] || Math.min(pa[1], pb[1], pc[1]) > box[3]) continue;
                self.set(f, test, small, region);
                count++;
            }
            return count;
        };

        /* The model's first intersection under the canvas pixel (x, y) (three.js's, with its
         * point and faceIndex), or null. */
        var intersection = function (x, y) {
            var ray = new T.Raycaster(), ndc = new T.Vector2(x / view.size[0] * 2 - 1, 1 - y / view.size[1] * 2);
            ray.setFromCamera(ndc, view.camera);
            ray.firstHitOnly = true;
            var found = ray.intersectObject(view.model, false);
            return found.length ? found[0] : null;
        };
        /* The surface point under the canvas pixel (x, y), or null. */
        self.hit = function (x, y) {
            var found = intersection(x, y);
            return found ? found.point : null;
        };
        /* The surface point and its outward normal ([x, y, z]) under the canvas pixel, or null. */
        self.hitFace = function (x, y) {
            var found = intersection(x, y);
            if (!found) return null;
            var f = found.faceIndex, a = self.corner(f, 0), b = self.corner(f, 1), c = self.corner(f, 2);
            var n = new T.Vector3(b[0] - a[0], b[1] - a[1], b[2] - a[2])
                .cross(new T.Vector3(c[0] - a[0], c[1] - a[1], c[2] - a[2])).normalize();
            return {point: found.point, normal: n.toArray()};
        };
        /* A ring of `diameter` mm at `point` across `normal`: where the access opening goes in. */
        self.showOpening = function (point, normal, diameter) {
            if (!view || !view.ready) return;
            view.clear("opening");
            if (point) {
                var n = new T.Vector3().fromArray(normal || [0, 0, 1]).normalize();
                var u = new T.Vector3(1, 0, 0);
                if (Math.abs(n.x) > 0.9) u.set(0, 1, 0);
                u.sub(n.clone().multiplyScalar(u.dot(n))).normalize();
                var v = n.clone().cross(u), r = Math.max(diameter, 1) / 2, pos = [], k, p0 = new T.Vector3().fromArray(point);
                var ring = function (t) {
                    return p0.clone().addScaledVector(u, r * Math.cos(t)).addScaledVector(v, r * Math.sin(t))
                        .addScaledVector(n, 0.3);
                };
                for (k = 0; k < 32; k++) {
                    var q0 = ring(2 * Math.PI * k / 32), q1 = ring(2 * Math.PI * (k + 1) / 32);
                    pos.push(q0.x, q0.y, q0.z, q1.x, q1.y, q1.z);
                }
                var geometry = new T.BufferGeometry();
                geometry.setAttribute("position", new T.Float32BufferAttribute(pos, 3));
                view.opening = new T.LineSegments(geometry, new T.LineBasicMaterial({color: 0xd9342b}));
                view.group.add(view.opening);
            }
            view.render();
        };
        /* A point of the model (x, y, z, mm) on the canvas, in its pixels (the tests stroke with it). */
        self.screenOf = function (q) {
            var v = new T.Vector3().fromArray(q).project(view.camera);
            return [(v.x + 1) / 2 * view.size[0], (1 - v.y) / 2 * view.size[1]];
        };

        /* -- the pointer: with a painting tool the left button paints; the right one turns the
         * view, the wheel zooms */
        var stroke = null;
        self.attach = function () {
            var canvas = view.renderer.domElement, lassoLine = null;
            var at = function (ev) {
                var r = canvas.getBoundingClientRect();
                return [ev.clientX - r.left, ev.clientY - r.top];
            };
            canvas.addEventListener("pointerdown", function (ev) {
                var tool = editor.paintTool();
                if (ev.button !== 0 || tool === "turn" || !self.faces) return;
                ev.preventDefault();
                if (tool === "opening") {  // the access opening goes in where the model is clicked
                    var q = at(ev), hit = self.hitFace(q[0], q[1]);
                    if (hit) editor.pickOpening(hit.point.toArray(), hit.normal);
                    return;
                }
                canvas.setPointerCapture(ev.pointerId);
                stroke = {tool: tool, points: [at(ev)], changed: 0};
                if (tool === "brush") move(ev);
            });
            var move = function (ev) {
                if (!stroke) return;
                var q = at(ev);
                if (stroke.tool === "brush") {
                    var p = self.hit(q[0], q[1]);
                    if (p) {
                        stroke.changed += self.dab(p, editor.brushRadius(), editor.paintRegion());
                        self.drawSoon();
                    }
                } else {
                    stroke.points.push(q);
                    showLasso(stroke.points);
                }
            };
            canvas.addEventListener("pointermove", move);
            var end = function (ev) {
                if (!stroke) return;
                var done = stroke;
                stroke = null;
                if (done.tool === "lasso") {
                    showLasso(null);
                    if (done.points.length >= 3) done.changed = self.lasso(done.points, editor.paintRegion(), editor.paintThrough());
                    self.draw();
                }
                if (done.changed) editor.painted();
            };
            canvas.addEventListener("pointerup", end);
            canvas.addEventListener("pointercancel", end);
            var showLasso = function (points) {
                if (!lassoLine) {
                    lassoLine = document.createElementNS("http://www.w3.org/2000/svg", "svg");
                    lassoLine.setAttribute("class", "mag-lasso");
                    lassoLine.appendChild(document.createElementNS("http://www.w3.org/2000/svg", "polyline"));
                    canvas.parentNode.appendChild(lassoLine);
                }
                lassoLine.style.display = points ? "" : "none";
                if (points) {
                    lassoLine.setAttribute("width", canvas.clientWidth);
                    lassoLine.setAttribute("height", canvas.clientHeight);
                    lassoLine.firstChild.setAttribute("points", points.concat([points[0]]).map(function (q) {
                        return q[0].toFixed(1) + "," + q[1].toFixed(1);
                    }).join(" "));
                }
            };
        };
    }

    function addPainting(self) {
        self.paintTool = ko.observable("turn");  // turn | brush | lasso
        self.paintRegion = ko.observable(1);     // 0: unpaint
        self.brushRadiusText = ko.observable("3");
        self.paintThrough = ko.observable(false);
        self.painter = new Painter(self);
        self.paintVersion = ko.observable(0);    // the painting changed (a stroke, undo, a load)
        self.brushRadius = function () {
            var r = parseFloat(self.brushRadiusText());
            return isFinite(r) ? Math.min(Math.max(r, 0.2), 50) : 3;
        };
        self.paintColours = REGION_COLOURS;
        self.regionChoices = [{value: 0, text: gettext("Unpainted (erase)")}];
        for (var r = 1; r <= REGIONS; r++) self.regionChoices.push({value: r, text: format(gettext("Region {n}"), {n: r})});
        /* Each region's own cells (the table under the fields); blank: the design's. */
        self.regionRows = [];
        for (r = 0; r <= REGIONS; r++) {
            self.regionRows.push({
                region: r, colour: REGION_COLOURS[r], name: ko.observable(r ? "" : gettext("unpainted")),
                cells: ko.observable(true), shape: ko.observable(""), size: ko.observable(""), gap: ko.observable(""),
                depth: ko.observable(""),
                count: ko.pureComputed((function (n) {
                    return function () {
                        var f = self.figures(), c = f && f.regions ? f.regions[String(n)] : undefined;
                        return c === undefined ? "" : String(c);
                    };
                })(r))
            });
        }
        self.hasPainting = ko.pureComputed(function () {
            self.paintVersion();
            return !!self.painter.paint() || self.painterOwn;
        });
        /* The painting is shown over the preview, not over the generated cells, a plan or a drawing. */
        self.viewMode.subscribe(function (mode) {
            var v = self.view;
            if (v && v.paint) {
                v.paint.visible = mode === "preview";
                v.render();
            }
            if (mode !== "preview") self.paintTool("turn");
        });
        self.paintTool.subscribe(function (tool) {
            if (tool === "opening" && self.view && self.view.ready) self.view.renderer.domElement.style.cursor = "crosshair";
            else if (self.view && self.view.ready) self.view.renderer.domElement.style.cursor = "";
            var v = self.view;
            if (!v || !v.ready) return;
            // painting: the left button paints, the right one turns the view
            v.controls.mouseButtons = tool === "turn" ? {LEFT: 0, MIDDLE: 1, RIGHT: 2} : {LEFT: -1, MIDDLE: 1, RIGHT: 0};
        });
        /* A stroke ended: the painting is a parameter change like any other. */
        self.ownPaint = null;     // the painting the model's 3MF brought (per triangle), if any
        self.painterOwn = false;  // what is painted is that, unchanged
        self.painted = function () {
            self.painterOwn = false;
            self.paintVersion(self.paintVersion() + 1);
        };
        self.clearPainting = function () {
            if (!self.painter.paint() && !self.painterOwn) return;
            self.painter.load(null);
            self.painted();
        };
        /* The painting and the regions' settings as parameters (editor_fields.js adds them): the
         * 3MF's own painting, while unchanged, is left to the server, which has it exactly. */
        self.paintParams = function () {
            var painted = self.painter.paint(), regions = [], paint = painted;
            if (self.painterOwn) paint = null;
            else if (!painted && self.ownPaint) paint = {faces: self.painter.faces, codes: {}};  // cleared
            if (painted || self.ownPaint) {
                self.regionRows.forEach(function (row) {
                    var entry = {region: row.region}, name = String(row.name() || "").trim();
                    if (row.region && name) entry.name = name;
                    if (!row.cells()) entry.cells = false;
                    if (row.shape()) entry.shape = row.shape();
                    if (String(row.size()).trim() !== "") entry.size = parseFloat(row.size());
                    if (String(row.gap()).trim() !== "") entry.gap = parseFloat(row.gap());
                    if (String(row.depth()).trim() !== "") entry.depth = parseFloat(row.depth());
                    if (Object.keys(entry).length > 1) regions.push(entry);
                });
            }
            return {paint: paint, regions: regions.length ? regions : null, outline: self.outlinePoints(),
                    access_at: self.accessAt()};
        };
        self.applyPaintParams = function (values) {
            var rows = {};
            if (values.access_at !== undefined) {
                self.accessNormal = null;
                self.accessAt(values.access_at || null);
            }
            if (values.outline !== undefined) {
                self.outlinePoints(values.outline || null);
                if (!values.outline) self.outlineName("");
                else if (!self.outlineName()) self.outlineName(gettext("own outline"));
            }
            (values.regions || []).forEach(function (e) { rows[e.region] = e; });
            self.regionRows.forEach(function (row) {
                var e = rows[row.region] || {};
                row.name(e.name || (row.region ? "" : gettext("unpainted")));
                row.cells(e.cells !== false);
                row.shape(e.shape || "");
                row.size(e.size === undefined || e.size === null ? "" : String(e.size));
                row.gap(e.gap === undefined || e.gap === null ? "" : String(e.gap));
                row.depth(e.depth === undefined || e.depth === null ? "" : String(e.depth));
            });
            if (values.paint !== undefined) {
                self.pendingPaint = values.paint;  // applied once its model is on show
                if (self.painter.faces) {
                    self.painterOwn = !values.paint && !!self.ownPaint;
                    self.painter.load(values.paint || self.ownPaint);
                    self.pendingPaint = undefined;
                }
                self.paintVersion(self.paintVersion() + 1);
            }
        };
        self.regionRows.forEach(function (row) {
            [row.name, row.cells, row.shape, row.size, row.gap, row.depth].forEach(function (o) {
                o.subscribe(function () { self.paintVersion(self.paintVersion() + 1); });
            });
        });
        /* A region's number typed wrongly: said beside the table, no request. */
        self.regionError = ko.pureComputed(function () {
            self.paintVersion();
            var bad = "";
            self.regionRows.forEach(function (row) {
                ["size", "gap", "depth"].forEach(function (key) {
                    var text = String(row[key]()).trim();
                    if (!bad && text !== "" && !isFinite(parseFloat(text))) {
                        bad = format(gettext("Region {n}: the {what} must be a number or blank (the design's)."),
                                     {n: row.region, what: key === "size" ? gettext("cell size") :
                                      key === "gap" ? gettext("gap") : gettext("cell depth")});
                    }
                });
            });
            return bad;
        });
        /* -- the access opening at a point picked on the model (the design's access_at) */
        self.accessAt = ko.observable(null);      // [x, y, z] mm in the placed model's frame, or null
        self.accessNormal = null;
        self.pickOpening = function (point, normal) {
            self.accessAt(point.map(function (x) { return Math.round(x * 100) / 100; }));
            self.accessNormal = normal;
        };
        self.clearOpening = function () { self.accessAt(null); };
        self.accessText = ko.pureComputed(function () {
            var p = self.accessAt();
            return p ? format(gettext("The access opening goes in at the point picked ({x}, {y}, {z} mm)."),
                              {x: p[0].toFixed(1), y: p[1].toFixed(1), z: p[2].toFixed(1)}) : "";
        });
        var accessDiameter = function () {
            var f = self.fields().filter(function (x) { return x.key === "access"; })[0];
            return f ? parseFloat(f.value()) || 0 : 10;
        };
        self.accessAt.subscribe(function (p) {
            self.painter.showOpening(p, self.accessNormal, accessDiameter());
            self.paintVersion(self.paintVersion() + 1);
        });

        /* -- an own cell outline from an SVG file (read on the server, in the preview child):
         * the design's cells take it, or a region's whose shape says "own outline" */
        self.outlinePoints = ko.observable(null);
        self.outlineName = ko.observable("");
        self.outlineError = ko.observable("");
        self.outlineBusy = ko.observable(false);
        self.outlinePoints.subscribe(function () { self.paintVersion(self.paintVersion() + 1); });
        self.useOutline = function () {
            var input = document.getElementById("mag-outline-file");
            self.outlineError("");
            if (!input || !input.files.length) {
                self.outlineError(gettext("Choose an SVG file first."));
                return;
            }
            var file = input.files[0];
            if (file.size > (1 << 20)) {
                self.outlineError(format(gettext("{name} is larger than 1 MB."), {name: file.name}));
                return;
            }
            var reader = new FileReader();
            self.outlineBusy(true);
            reader.onload = function () {
                M.api.outline(String(reader.result)).done(function (reply) {
                    self.outlineName(file.name);
                    self.outlinePoints(reply.points);
                }).fail(function (xhr) {
                    self.outlineError(self.requestError(xhr));
                }).always(function () { self.outlineBusy(false); });
            };
            reader.onerror = function () {
                self.outlineBusy(false);
                self.outlineError(format(gettext("{name} cannot be read."), {name: file.name}));
            };
            reader.readAsText(file);
        };
        self.removeOutline = function () {
            self.outlineName("");
            self.outlinePoints(null);
        };
        /* The outline drawn in a 60 x 60 box (numbers only, as an SVG polygon's points). */
        self.outlineDrawing = ko.pureComputed(function () {
            var pts = self.outlinePoints();
            if (!pts || !pts.length) return "";
            return pts.map(function (q) {
                return (30 + 28 * Number(q[0])).toFixed(1) + "," + (30 - 28 * Number(q[1])).toFixed(1);
            }).join(" ");
        });

        /* The model on show: painting starts from the saved painting, else the 3MF's own. */
        self.paintModel = function (THREE, positions, indices, own) {
            self.painter.setModel(THREE, self.view, positions, indices);
            if (!self.paintAttached) {
                self.painter.attach();
                self.paintAttached = true;
            }
            self.ownPaint = own || null;
            self.painterOwn = false;
            if (self.pendingPaint && self.pendingPaint.faces === indices.length / 3) {
                self.painter.load(self.pendingPaint);
            } else if (own) {
                self.painter.load(own);
                self.painterOwn = true;
            }
            self.pendingPaint = undefined;
            if (self.accessAt()) self.painter.showOpening(self.accessAt(), self.accessNormal, accessDiameter());
            self.paintVersion(self.paintVersion() + 1);
        };
    }

    window.MagnetophoreticEditor = $.extend(window.MagnetophoreticEditor || {}, {
        addPainting: addPainting, encodePaint: encode, decodePaint: decodeCode, REGION_COLOURS: REGION_COLOURS
    });
})();
