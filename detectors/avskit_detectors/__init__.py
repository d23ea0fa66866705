"""Built-in avskit components: detectors."""
