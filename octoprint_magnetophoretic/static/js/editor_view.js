/*
 * Magnetophoretic editor: the 3D view (three.js from static/vendor/three, loaded when the tab is
 * first shown) and the helpers the editor's modules share, as window.MagnetophoreticEditor.
 */
(function () {
    var COLOURS = {ok: 0x2e9b4f, adjusted: 0xe0a100, not_injectable: 0xd9342b, too_close: 0x9b3bd1,
                   // the generated design coloured by the eraser's reach from inside
                   erasable: 0x2e9b4f, not_erasable: 0xc2185b,
                   // the Draw step: what each cell will show after the magnet's drawing
                   dark: 0x222222, light: 0xe6e8eb, unreachable_dark: 0xd9342b, unreachable: 0xe0a100};

    function decode(b64, Type) {
        var raw = atob(b64), bytes = new Uint8Array(raw.length);
        for (var i = 0; i < raw.length; i++) bytes[i] = raw.charCodeAt(i);
        return new Type(bytes.buffer);
    }

    function format(text, values) {
        return text.replace(/\{(\w+)\}/g, function (m, key) {
            return values[key] !== undefined ? values[key] : m;
        });
    }

    /* What is wrong with a number typed into a field of range [lo, hi] (`unit` beside it), or "". */
    function rangeError(value, lo, hi, unit) {
        var x = typeof value === "number" ? value : parseFloat(value);
        if (String(value === undefined || value === null ? "" : value).trim() === "" || !isFinite(x)) {
            return gettext("Enter a number.");
        }
        if (x >= lo - 1e-9 && x <= hi + 1e-9) return "";
        return format(gettext("{value} {unit} is out of range: {lo}–{hi} {unit}."),
                      {value: value, unit: unit || "", lo: lo, hi: hi});
    }

    var threeLoading = null;
    function loadThree() {
        if (window.MagnetophoreticTHREE) return $.Deferred().resolve(window.MagnetophoreticTHREE).promise();
        if (!threeLoading) {
            threeLoading = $.Deferred();
            var script = document.createElement("script");
            script.src = BASEURL + "plugin/magnetophoretic/static/vendor/three/three.min.js";
            script.onload = function () { threeLoading.resolve(window.MagnetophoreticTHREE); };
            script.onerror = function () { threeLoading.reject(); };
            document.head.appendChild(script);
        }
        return threeLoading.promise();
    }

    /* The 3D view: the model, cell outlines (preview) or generated cells, orbit and zoom. */
    function View(element) {
        var self = this;
        self.ready = false;
        self.init = function (THREE) {
            self.T = THREE;
            self.renderer = new THREE.WebGLRenderer({antialias: true, preserveDrawingBuffer: true});
            self.renderer.setPixelRatio(window.devicePixelRatio || 1);
            element.appendChild(self.renderer.domElement);
            self.scene = new THREE.Scene();
            self.scene.background = new THREE.Color(0xf4f5f7);
            self.camera = new THREE.PerspectiveCamera(35, 1, 0.5, 5000);
            self.camera.up.set(0, 0, 1);
            self.scene.add(new THREE.HemisphereLight(0xffffff, 0x777788, 1.6));
            var sun = new THREE.DirectionalLight(0xffffff, 1.4);
            sun.position.set(1, -2, 3);
            self.camera.add(sun);
            self.scene.add(self.camera);
            var grid = new THREE.GridHelper(220, 22, 0xbbbbbb, 0xdddddd);
            grid.rotation.x = Math.PI / 2;
            self.scene.add(grid);
            self.controls = new THREE.OrbitControls(self.camera, self.renderer.domElement);
            self.controls.addEventListener("change", self.render);
            self.group = new THREE.Group();
            self.scene.add(self.group);
            self.ready = true;
            self.resize();
            $(window).on("resize", self.resize);
        };
        self.resize = function () {
            if (!self.ready) return;
            // a box the user sizes (the editor's, CSS resize) gives its height; else 0.62 of the width
            var w = element.clientWidth || 600;
            var h = $(element).hasClass("mag-resizable") ? Math.max(160, element.clientHeight) :
                Math.max(320, Math.round(w * 0.62));
            if (self.size && self.size[0] === w && self.size[1] === h) return self.render();
            self.size = [w, h];
            self.renderer.setSize(w, h);
            self.camera.aspect = w / h;
            self.camera.updateProjectionMatrix();
            self.render();
        };
        self.render = function () {
            if (self.ready) self.renderer.render(self.scene, self.camera);
        };
        self.clear = function (what) {
            if (!self[what]) return;
            self.group.remove(self[what]);
            self[what].geometry.dispose();
            self[what] = null;
        };
        self.setModel = function (positions, indices, bounds) {
            var T = self.T;
            self.clear("model");
            var geometry = new T.BufferGeometry();
            geometry.setAttribute("position", new T.BufferAttribute(positions, 3));
            geometry.setIndex(new T.BufferAttribute(indices, 1));
            geometry.computeVertexNormals();
            self.model = new T.Mesh(geometry, new T.MeshStandardMaterial({color: 0xc9ccd1, roughness: 0.8,
                                                                          metalness: 0.0, polygonOffset: true,
                                                                          polygonOffsetFactor: 1}));
            self.group.add(self.model);
            self.frame(bounds);
        };
        /* The camera looking at the box `bounds` ([[x, y, z], [x, y, z]], mm) from the front right. */
        self.frame = function (bounds) {
            var T = self.T;
            self.lastBounds = bounds;
            var lo = new T.Vector3().fromArray(bounds[0]), hi = new T.Vector3().fromArray(bounds[1]);
            var centre = lo.clone().add(hi).multiplyScalar(0.5), size = Math.max(hi.clone().sub(lo).length(), 1);
            self.controls.target.copy(centre);
            self.camera.position.set(centre.x + size * 0.55, centre.y - size * 1.0, centre.z + size * 0.5);
            self.camera.near = size / 100;
            self.camera.far = size * 20;
            self.camera.updateProjectionMatrix();
            self.controls.update();
            self.render();
        };
        self.setOutlines = function (points, counts, status) {
            var T = self.T;
            self.clear("path");
            self.clear("outlines");
            self.clear("cells");
            var segments = 0, i;
            for (i = 0; i < counts.length; i++) segments += counts[i];
            var pos = new Float32Array(segments * 6), col = new Float32Array(segments * 6);
            var start = 0, w = 0, c = new T.Color();
            for (i = 0; i < counts.length; i++) {
                c.setHex(COLOURS[status[i]] || 0x333333);
                for (var k = 0; k < counts[i]; k++) {
                    var a = start + k, b = start + (k + 1) % counts[i];
                    pos.set([points[3 * a], points[3 * a + 1], points[3 * a + 2],
                             points[3 * b], points[3 * b + 1], points[3 * b + 2]], w * 6);
                    col.set([c.r, c.g, c.b, c.r, c.g, c.b], w * 6);
                    w++;
                }
                start += counts[i];
            }
            var geometry = new T.BufferGeometry();
            geometry.setAttribute("position", new T.BufferAttribute(pos, 3));
            geometry.setAttribute("color", new T.BufferAttribute(col, 3));
            self.outlines = new T.LineSegments(geometry, new T.LineBasicMaterial({vertexColors: true}));
            self.group.add(self.outlines);
            self.render();
        };
        /* Cells coloured by `status` (one per cell; `colours` maps a status to a colour, the
         * editor's own by default), `highlight`ed ones blue. */
        self.setCells = function (triangles, counts, status, highlight, colours) {
            var T = self.T, palette = colours || COLOURS;
            self.clear("path");
            self.clear("outlines");
            self.clear("cells");
            var col = new Float32Array(triangles.length), start = 0, c = new T.Color();
            self.cellRanges = [];
            for (var i = 0; i < counts.length; i++) {
                c.setHex(highlight && highlight[i] ? 0x1f6fd6 : (palette[status[i]] || 0x333333));
                for (var k = 0; k < counts[i]; k++) col.set([c.r, c.g, c.b], (start + k) * 3);
                start += counts[i];
            }
            var geometry = new T.BufferGeometry();
            geometry.setAttribute("position", new T.BufferAttribute(triangles, 3));
            geometry.setAttribute("color", new T.BufferAttribute(col, 3));
            geometry.computeVertexNormals();
            self.cells = new T.Mesh(geometry, new T.MeshStandardMaterial({vertexColors: true, roughness: 0.6}));
            self.group.add(self.cells);
            self.render();
        };
        /* A polyline through `points` (flat x, y, z, mm): the magnet's path over the cells (as
         * segments: the vendored three.js bundle has LineSegments, not Line). */
        self.setPath = function (points) {
            var T = self.T, n = points.length / 3;
            self.clear("path");
            if (n < 2) return self.render();
            var pairs = new Float32Array((n - 1) * 6);
            for (var i = 0; i < n - 1; i++) pairs.set(points.subarray(3 * i, 3 * i + 6), 6 * i);
            var geometry = new T.BufferGeometry();
            geometry.setAttribute("position", new T.BufferAttribute(pairs, 3));
            self.path = new T.LineSegments(geometry, new T.LineBasicMaterial({color: 0x1f6fd6}));
            self.group.add(self.path);
            self.render();
        };
    }

    /* The live print view's extras: boxes outlined round cells, a plane at the layer reached. */
    View.prototype.setBoxes = function (boxes) {
        var T = this.T;
        this.clear("boxes");
        if (!boxes.length) return this.render();
        var pos = new Float32Array(boxes.length * 72), w = 0;
        var edges = [[0, 1], [1, 3], [3, 2], [2, 0], [4, 5], [5, 7], [7, 6], [6, 4], [0, 4], [1, 5], [2, 6], [3, 7]];
        boxes.forEach(function (b) {
            var lo = b[0], hi = b[1], m = 0.3;
            var corner = function (k) {
                return [(k & 1 ? hi[0] + m : lo[0] - m), (k & 2 ? hi[1] + m : lo[1] - m), (k & 4 ? hi[2] + m : lo[2] - m)];
            };
            edges.forEach(function (e) {
                pos.set(corner(e[0]).concat(corner(e[1])), w);
                w += 6;
            });
        });
        var geometry = new T.BufferGeometry();
        geometry.setAttribute("position", new T.BufferAttribute(pos, 3));
        this.boxes = new T.LineSegments(geometry, new T.LineBasicMaterial({color: 0xe07a00}));
        this.group.add(this.boxes);
        this.render();
    };
    View.prototype.setPlane = function (z, bounds) {
        var T = this.T;
        this.clear("plane");
        if (z === null || z === undefined || !bounds) return this.render();
        var lo = bounds[0], hi = bounds[1], m = 4;
        var geometry = new T.BufferGeometry();
        geometry.setAttribute("position", new T.BufferAttribute(new Float32Array([
            lo[0] - m, lo[1] - m, z, hi[0] + m, lo[1] - m, z, hi[0] + m, hi[1] + m, z,
            lo[0] - m, lo[1] - m, z, hi[0] + m, hi[1] + m, z, lo[0] - m, hi[1] + m, z]), 3));
        this.plane = new T.Mesh(geometry, new T.MeshBasicMaterial({color: 0x1f6fd6, transparent: true, opacity: 0.18,
                                                                    side: T.DoubleSide, depthWrite: false}));
        this.group.add(this.plane);
        this.render();
    };

    window.MagnetophoreticEditor = $.extend(window.MagnetophoreticEditor || {}, {
        View: View, loadThree: loadThree, decode: decode, format: format, rangeError: rangeError, COLOURS: COLOURS
    });
})();
