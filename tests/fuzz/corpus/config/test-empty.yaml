# Only a comment: no configuration at all.
