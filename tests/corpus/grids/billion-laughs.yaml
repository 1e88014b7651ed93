name: laughs
presets:
  a0: &a0 { x: ["lol"] }
  a1: &a1 { x: [*a0, *a0, *a0, *a0, *a0, *a0, *a0, *a0, *a0] }
  a2: &a2 { x: [*a1, *a1, *a1, *a1, *a1, *a1, *a1, *a1, *a1] }
  a3: &a3 { x: [*a2, *a2, *a2, *a2, *a2, *a2, *a2, *a2, *a2] }
  a4: &a4 { x: [*a3, *a3, *a3, *a3, *a3, *a3, *a3, *a3, *a3] }
  a5: &a5 { x: [*a4, *a4, *a4, *a4, *a4, *a4, *a4, *a4, *a4] }
  a6: &a6 { x: [*a5, *a5, *a5, *a5, *a5, *a5, *a5, *a5, *a5] }
  a7: &a7 { x: [*a6, *a6, *a6, *a6, *a6, *a6, *a6, *a6, *a6] }
  a8: &a8 { x: [*a7, *a7, *a7, *a7, *a7, *a7, *a7, *a7, *a7] }
  a9: &a9 { x: [*a8, *a8, *a8, *a8, *a8, *a8, *a8, *a8, *a8] }
base: { model: { name: r_tcn } }
