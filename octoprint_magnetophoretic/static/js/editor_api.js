/*
 * Magnetophoretic editor: the client of the plugin's editor routes (editor_api.py). Every call
 * returns OctoPrint's jQuery promise; `error(xhr)` is the message a refusal carries.
 */
(function () {
    var BASE = "plugin/magnetophoretic/editor/";
    // the editor's one text formatter (editor_view.js, loaded first)
    var format = function (text, values) { return window.MagnetophoreticEditor.format(text, values); };

    window.MagnetophoreticEditor = $.extend(window.MagnetophoreticEditor || {}, {
        api: {
            parameters: function () { return OctoPrint.get(BASE + "parameters"); },
            model: function (data) { return OctoPrint.postJson(BASE + "model", data); },
            preview: function (data) { return OctoPrint.postJson(BASE + "preview", data); },
            generate: function (data) { return OctoPrint.postJson(BASE + "generate", data); },
            outline: function (svg) { return OctoPrint.postJson(BASE + "outline", {svg: svg}); },
            cancel: function () { return OctoPrint.postJson(BASE + "cancel", {}); },
            open: function (design) { return OctoPrint.postJson(BASE + "open", {design: design}); },
            session: function () { return OctoPrint.get(BASE + "session"); },
            saveSession: function (state) { return OctoPrint.putJson(BASE + "session", state); },
            cancelSlice: function (path) { return OctoPrint.postJson(BASE + "slice/cancel", {path: path}); },
            job: function () { return OctoPrint.get(BASE + "job"); },
            processed: function () { return OctoPrint.get(BASE + "processed"); },
            plan: function (path) { return OctoPrint.get(BASE + "plan?path=" + encodeURIComponent(path)); },
            downloadUrl: function (designId, kind) {
                return BASEURL + BASE + "download/" + encodeURIComponent(designId) + "/" + kind;
            },
            /* The reason a request failed, in words: the plugin's {"error"}, OctoPrint's
             * {"error"|"description"|"message"}, else what the status means. OctoPrint's upload
             * rejects with [xhr, status, error] and a bare XMLHttpRequest (no responseJSON). */
            error: function (xhr) {
                if (Array.isArray(xhr)) xhr = xhr[0] || {};
                xhr = xhr || {};
                var body = xhr.responseJSON;
                if (!body && xhr.responseText) {
                    try { body = JSON.parse(xhr.responseText); } catch (e) { body = null; }
                }
                body = body || {};
                var text = body.error || body.description || body.message;
                if (text) return String(text);
                if (!xhr.status) return gettext("The server did not answer: is OctoPrint running?");
                if (xhr.status === 413) return gettext("The file is too large for the server.");
                if (xhr.status === 415) return gettext("The server does not take this kind of file.");
                if (xhr.status === 403) return gettext("You do not have the permission for this.");
                return format(gettext("The request failed ({status} {text})."), {status: xhr.status, text: xhr.statusText || ""});
            }
        }
    });
})();
