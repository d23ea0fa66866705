"""Built-in avskit components: planners."""
