# A configuration with a YAML syntax error on line 6 (an unclosed flow sequence).
run:
  duration_s: 10
vehicles:
  - {id: a}
  - {id: b, start: [0, 0, 0}
algorithm: {name: patrol}
