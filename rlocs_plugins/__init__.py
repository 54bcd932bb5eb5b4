"""The built-in plugins of rlocs, registered through entry points like any third party's."""
