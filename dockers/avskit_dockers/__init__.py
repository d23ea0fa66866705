"""Built-in avskit components: dockers."""
