"""The plugin's child processes: how one is started, limited and talked to (`children`), and what
runs in one (`worker`: processing, bundle reading, drawing; `editor`: the design editor's preview
and generation), so native code that crashes or runs out of memory never takes OctoPrint down."""
