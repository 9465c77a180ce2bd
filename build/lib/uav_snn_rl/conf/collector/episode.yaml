# One complete episode per update with the current policy (the paper protocol; one env)
kind: episode
