"""The baseline policies: the paper's scripted controller and its variants, and the policy classes (scripted, random, SB3 models) that drive an env through its interface."""
