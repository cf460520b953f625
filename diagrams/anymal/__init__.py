"""ANYmal PIDC scenario family (thesis sec. 5.5)."""
