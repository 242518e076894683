"""Tools above everything: the evaluation (measures, reports), the shipped check battery, seed sets and the command line."""
