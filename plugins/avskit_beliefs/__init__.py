"""Built-in avskit components: beliefs."""
