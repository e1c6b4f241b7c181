<?xml version="1.0" encoding="UTF-8"?>
<testsuites name="sdab certify" tests="71" failures="0">
  <testsuite name="sdab-certify" tests="71" failures="0" errors="0" skipped="0">
    <testcase classname="sdab.certify.prove" name="prove">
      <system-out>prove: passed</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/pendulum-stabilize/lin">
      <system-out>check/pendulum-stabilize/lin: passed</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/pendulum-stabilize/pwl">
      <system-out>check/pendulum-stabilize/pwl: FAILED (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/pendulum-stabilize/hyp">
      <system-out>check/pendulum-stabilize/hyp: FAILED (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/pendulum-avoid/lin">
      <system-out>check/pendulum-avoid/lin: passed</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/pendulum-avoid/pwl">
      <system-out>check/pendulum-avoid/pwl: FAILED (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/pendulum-avoid/hyp">
      <system-out>check/pendulum-avoid/hyp: FAILED (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/lunar-stabilize/lin">
      <system-out>check/lunar-stabilize/lin: passed</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/lunar-stabilize/pwl">
      <system-out>check/lunar-stabilize/pwl: FAILED (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/lunar-stabilize/hyp">
      <system-out>check/lunar-stabilize/hyp: FAILED (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/highway-braking/lin">
      <system-out>check/highway-braking/lin: passed</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/highway-braking/pwl">
      <system-out>check/highway-braking/pwl: passed</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/highway-braking/hyp">
      <system-out>check/highway-braking/hyp: FAILED (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/highway-braking-rss/lin">
      <system-out>check/highway-braking-rss/lin: passed</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/highway-braking-rss/pwl">
      <system-out>check/highway-braking-rss/pwl: passed</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/highway-braking-rss/hyp">
      <system-out>check/highway-braking-rss/hyp: FAILED (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-stabilize/lin">
      <system-out>fuzz-rollouts/pendulum-stabilize/lin: passed, 1849 steps in 8 examples, max violation 0, p_upper_95 0.00162</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-stabilize/lin">
      <system-out>fuzz-states/pendulum-stabilize/lin: passed, 22 steps in 12 examples, max violation 0, p_upper_95 0.127</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-stabilize/pwl">
      <system-out>fuzz-rollouts/pendulum-stabilize/pwl: passed, 2255 steps in 14 examples, max violation 0, p_upper_95 0.00133</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-stabilize/pwl">
      <system-out>fuzz-states/pendulum-stabilize/pwl: passed, 31 steps in 12 examples, max violation 0, p_upper_95 0.0921</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-stabilize/hyp">
      <system-out>fuzz-rollouts/pendulum-stabilize/hyp: passed, 2670 steps in 13 examples, max violation 0, p_upper_95 0.00112</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-stabilize/hyp">
      <system-out>fuzz-states/pendulum-stabilize/hyp: passed, 36 steps in 12 examples, max violation 0, p_upper_95 0.0798</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-stabilize/clip">
      <system-out>fuzz-rollouts/pendulum-stabilize/clip: passed, 1614 steps in 8 examples, max violation 0, p_upper_95 0.00185</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-stabilize/clip">
      <system-out>fuzz-states/pendulum-stabilize/clip: passed, 44 steps in 12 examples, max violation 0, p_upper_95 0.0658</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-avoid/lin">
      <system-out>fuzz-rollouts/pendulum-avoid/lin: passed, 2132 steps in 8 examples, max violation 0, p_upper_95 0.0014</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-avoid/lin">
      <system-out>fuzz-states/pendulum-avoid/lin: passed, 38 steps in 12 examples, max violation 0, p_upper_95 0.0758</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-avoid/pwl">
      <system-out>fuzz-rollouts/pendulum-avoid/pwl: passed, 2502 steps in 25 examples, max violation 0, p_upper_95 0.0012</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-avoid/pwl">
      <system-out>fuzz-states/pendulum-avoid/pwl: passed, 31 steps in 12 examples, max violation 0, p_upper_95 0.0921</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-avoid/hyp">
      <system-out>fuzz-rollouts/pendulum-avoid/hyp: passed, 1618 steps in 8 examples, max violation 0, p_upper_95 0.00185</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-avoid/hyp">
      <system-out>fuzz-states/pendulum-avoid/hyp: passed, 30 steps in 12 examples, max violation 0, p_upper_95 0.095</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/lunar-stabilize/lin">
      <system-out>fuzz-rollouts/lunar-stabilize/lin: passed, 3282 steps in 36 examples, max violation 0, p_upper_95 0.000912</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/lunar-stabilize/lin">
      <system-out>fuzz-states/lunar-stabilize/lin: passed, 43 steps in 12 examples, max violation 0, p_upper_95 0.0673</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/lunar-stabilize/pwl">
      <system-out>fuzz-rollouts/lunar-stabilize/pwl: passed, 1500 steps in 18 examples, max violation 0, p_upper_95 0.002</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/lunar-stabilize/pwl">
      <system-out>fuzz-states/lunar-stabilize/pwl: passed, 30 steps in 12 examples, max violation 0, p_upper_95 0.095</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/lunar-stabilize/hyp">
      <system-out>fuzz-rollouts/lunar-stabilize/hyp: passed, 1615 steps in 8 examples, max violation 0, p_upper_95 0.00185</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/lunar-stabilize/hyp">
      <system-out>fuzz-states/lunar-stabilize/hyp: passed, 25 steps in 12 examples, max violation 0, p_upper_95 0.113</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/highway-braking/lin">
      <system-out>fuzz-rollouts/highway-braking/lin: passed, 164 steps in 42 examples, max violation 0, p_upper_95 0.0181</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/highway-braking/lin">
      <system-out>fuzz-states/highway-braking/lin: passed, 14 steps in 6 examples, max violation 0, p_upper_95 0.193</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/highway-braking/pwl">
      <system-out>fuzz-rollouts/highway-braking/pwl: passed, 187 steps in 58 examples, max violation 0, p_upper_95 0.0159</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/highway-braking/pwl">
      <system-out>fuzz-states/highway-braking/pwl: passed, 11 steps in 6 examples, max violation 0, p_upper_95 0.238</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/btd3_lin_seed0">
      <system-out>audit/highway-braking/btd3_lin_seed0: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/btd3_lin_seed1">
      <system-out>audit/highway-braking/btd3_lin_seed1: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/btd3_lin_seed2">
      <system-out>audit/highway-braking/btd3_lin_seed2: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/btd3_pwl_seed0">
      <system-out>audit/highway-braking/btd3_pwl_seed0: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/btd3_pwl_seed1">
      <system-out>audit/highway-braking/btd3_pwl_seed1: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/btd3_pwl_seed2">
      <system-out>audit/highway-braking/btd3_pwl_seed2: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/td3_none_seed0">
      <system-out>audit/highway-braking/td3_none_seed0: FAILED, 90 steps in 1 examples, max violation 17.9 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/td3_none_seed1">
      <system-out>audit/highway-braking/td3_none_seed1: FAILED, 16 steps in 1 examples, max violation 6.84 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/td3_none_seed2">
      <system-out>audit/highway-braking/td3_none_seed2: FAILED, 100 steps in 1 examples, max violation 9.64 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/lunar-stabilize/bsac_hyp_seed0">
      <system-out>audit/lunar-stabilize/bsac_hyp_seed0: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/lunar-stabilize/bsac_hyp_seed1">
      <system-out>audit/lunar-stabilize/bsac_hyp_seed1: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/lunar-stabilize/bsac_lin_seed0">
      <system-out>audit/lunar-stabilize/bsac_lin_seed0: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/lunar-stabilize/bsac_lin_seed1">
      <system-out>audit/lunar-stabilize/bsac_lin_seed1: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/lunar-stabilize/sac_none_seed0">
      <system-out>audit/lunar-stabilize/sac_none_seed0: FAILED, 100 steps in 1 examples, max violation 0.115 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/lunar-stabilize/sac_none_seed1">
      <system-out>audit/lunar-stabilize/sac_none_seed1: FAILED, 100 steps in 1 examples, max violation 0.15 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/bsac_hyp_seed0">
      <system-out>audit/pendulum-avoid/bsac_hyp_seed0: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/bsac_hyp_seed1">
      <system-out>audit/pendulum-avoid/bsac_hyp_seed1: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/bsac_lin_seed0">
      <system-out>audit/pendulum-avoid/bsac_lin_seed0: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/bsac_lin_seed1">
      <system-out>audit/pendulum-avoid/bsac_lin_seed1: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/bsac_pwl_seed0">
      <system-out>audit/pendulum-avoid/bsac_pwl_seed0: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/bsac_pwl_seed1">
      <system-out>audit/pendulum-avoid/bsac_pwl_seed1: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/sac_none_seed0">
      <system-out>audit/pendulum-avoid/sac_none_seed0: FAILED, 100 steps in 1 examples, max violation 3.47 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/sac_none_seed1">
      <system-out>audit/pendulum-avoid/sac_none_seed1: FAILED, 100 steps in 1 examples, max violation 3.41 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/bsac_hyp_seed0">
      <system-out>audit/pendulum-stabilize/bsac_hyp_seed0: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/bsac_hyp_seed1">
      <system-out>audit/pendulum-stabilize/bsac_hyp_seed1: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/bsac_lin_seed0">
      <system-out>audit/pendulum-stabilize/bsac_lin_seed0: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/bsac_lin_seed1">
      <system-out>audit/pendulum-stabilize/bsac_lin_seed1: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/bsac_pwl_seed0">
      <system-out>audit/pendulum-stabilize/bsac_pwl_seed0: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/bsac_pwl_seed1">
      <system-out>audit/pendulum-stabilize/bsac_pwl_seed1: passed, 100 steps in 1 examples, max violation 0, p_upper_95 0.0295</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/sac_none_seed0">
      <system-out>audit/pendulum-stabilize/sac_none_seed0: FAILED, 100 steps in 1 examples, max violation 2.78 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/sac_none_seed1">
      <system-out>audit/pendulum-stabilize/sac_none_seed1: FAILED, 100 steps in 1 examples, max violation 2.31 (informational: not required)</system-out>
    </testcase>
  </testsuite>
</testsuites>
