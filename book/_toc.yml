format: jb-book
root: index
parts:
  - caption: The problem
    numbered: true
    chapters:
      - file: chapters/01_bipedal_walker
      - file: chapters/02_tabular_limits
