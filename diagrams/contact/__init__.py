"""Contact scenario family (thesis ch. 5): LWR wiping and the four-arm hand."""
