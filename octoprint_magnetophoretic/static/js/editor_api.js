/*
 * Magnetophoretic editor: the client of the plugin's editor routes (editor_api.py). Every call
 * returns OctoPrint's jQuery promise; `error(xhr)` is the message a refusal carries.
 */
(function () {
    var BASE = "plugin/magnetophoretic/editor/";

    window.MagnetophoreticEditor = $.extend(window.MagnetophoreticEditor || {}, {
        api: {
            parameters: function () { return OctoPrint.get(BASE + "parameters"); },
            model: function (data) { return OctoPrint.postJson(BASE + "model", data); },
            preview: function (data) { return OctoPrint.postJson(BASE + "preview", data); },
            generate: function (data) { return OctoPrint.postJson(BASE + "generate", data); },
            cancel: function () { return OctoPrint.postJson(BASE + "cancel", {}); },
            job: function () { return OctoPrint.get(BASE + "job"); },
            processed: function () { return OctoPrint.get(BASE + "processed"); },
            plan: function (path) { return OctoPrint.get(BASE + "plan?path=" + encodeURIComponent(path)); },
            downloadUrl: function (designId, kind) {
                return BASEURL + BASE + "download/" + encodeURIComponent(designId) + "/" + kind;
            },
            /* The reason a request failed: the plugin's {"error"}, OctoPrint's {"description"}, or the status. */
            error: function (xhr) {
                var body = xhr.responseJSON || {};
                return body.error || body.description || (xhr.status + " " + xhr.statusText);
            }
        }
    });
})();
