"""The torch networks of the built-in plugins, imported when a plugin is built."""
