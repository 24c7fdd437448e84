name: demo
kind: procedural
