# Table I row (A) Static Circle: The default ring held still: the paper's turning mode.
name: a_static_circle
kind: static
label: "(A) Static Circle"
description: "The default ring held still: the paper's turning mode."
duration_s: 60
start_shape: circle
