"""The plugin's HTTP routes (mixins of the plugin class): the API, the design store and /draw
(`api`), the design editor (`editor`). Each checks a permission and the request, then delegates."""
