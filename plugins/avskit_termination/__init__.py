"""Built-in avskit components: termination."""
