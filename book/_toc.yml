format: jb-book
root: index
parts:
  - caption: Using the repository
    chapters:
      - file: guide
      - file: chapters/00_ten_minutes
  - caption: The problem
    numbered: true
    chapters:
      - file: chapters/01_bipedal_walker
      - file: chapters/02_tabular_limits
  - caption: Off-policy actor-critics
    numbered: true
    chapters:
      - file: chapters/03_ddpg
      - file: chapters/04_td3
      - file: chapters/05_sac
      - file: chapters/05b_tqc
  - caption: On-policy
    numbered: true
    chapters:
      - file: chapters/06_ppo
  - caption: Results
    numbered: true
    chapters:
      - file: chapters/07_results
      - file: chapters/08_reproducing_the_report
  - caption: Beyond the report
    numbered: true
    chapters:
      - file: chapters/09_hardcore
  - caption: Appendix
    chapters:
      - file: chapters/10_making_it_fast
