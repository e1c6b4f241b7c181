<?xml version="1.0" encoding="UTF-8"?>
<testsuites name="sdab certify" tests="52" failures="0">
  <testsuite name="sdab-certify" tests="52" failures="0" errors="0" skipped="0">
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
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-stabilize/lin">
      <system-out>fuzz-rollouts/pendulum-stabilize/lin: passed, 3329 steps in 12 examples, max violation 0, p_upper_95 0.000899</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-stabilize/lin">
      <system-out>fuzz-states/pendulum-stabilize/lin: passed, 25 steps in 12 examples, max violation 0, p_upper_95 0.113</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-stabilize/pwl">
      <system-out>fuzz-rollouts/pendulum-stabilize/pwl: passed, 2849 steps in 16 examples, max violation 0, p_upper_95 0.00105</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-stabilize/pwl">
      <system-out>fuzz-states/pendulum-stabilize/pwl: passed, 25 steps in 12 examples, max violation 0, p_upper_95 0.113</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-stabilize/hyp">
      <system-out>fuzz-rollouts/pendulum-stabilize/hyp: passed, 2621 steps in 12 examples, max violation 0, p_upper_95 0.00114</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-stabilize/hyp">
      <system-out>fuzz-states/pendulum-stabilize/hyp: passed, 36 steps in 12 examples, max violation 0, p_upper_95 0.0798</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-stabilize/clip">
      <system-out>fuzz-rollouts/pendulum-stabilize/clip: passed, 2880 steps in 16 examples, max violation 0, p_upper_95 0.00104</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-stabilize/clip">
      <system-out>fuzz-states/pendulum-stabilize/clip: passed, 51 steps in 12 examples, max violation 0, p_upper_95 0.057</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-avoid/lin">
      <system-out>fuzz-rollouts/pendulum-avoid/lin: passed, 3505 steps in 12 examples, max violation 0, p_upper_95 0.000854</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-avoid/lin">
      <system-out>fuzz-states/pendulum-avoid/lin: passed, 33 steps in 12 examples, max violation 0, p_upper_95 0.0868</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-avoid/pwl">
      <system-out>fuzz-rollouts/pendulum-avoid/pwl: passed, 2178 steps in 15 examples, max violation 0, p_upper_95 0.00137</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-avoid/pwl">
      <system-out>fuzz-states/pendulum-avoid/pwl: passed, 31 steps in 12 examples, max violation 0, p_upper_95 0.0921</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-avoid/hyp">
      <system-out>fuzz-rollouts/pendulum-avoid/hyp: passed, 2621 steps in 15 examples, max violation 0, p_upper_95 0.00114</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-avoid/hyp">
      <system-out>fuzz-states/pendulum-avoid/hyp: passed, 32 steps in 12 examples, max violation 0, p_upper_95 0.0894</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/lunar-stabilize/lin">
      <system-out>fuzz-rollouts/lunar-stabilize/lin: passed, 4346 steps in 37 examples, max violation 0, p_upper_95 0.000689</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/lunar-stabilize/lin">
      <system-out>fuzz-states/lunar-stabilize/lin: passed, 28 steps in 12 examples, max violation 0, p_upper_95 0.101</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/lunar-stabilize/pwl">
      <system-out>fuzz-rollouts/lunar-stabilize/pwl: passed, 3173 steps in 20 examples, max violation 0, p_upper_95 0.000944</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/lunar-stabilize/pwl">
      <system-out>fuzz-states/lunar-stabilize/pwl: passed, 41 steps in 12 examples, max violation 0, p_upper_95 0.0705</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/lunar-stabilize/hyp">
      <system-out>fuzz-rollouts/lunar-stabilize/hyp: passed, 3121 steps in 23 examples, max violation 0, p_upper_95 0.000959</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/lunar-stabilize/hyp">
      <system-out>fuzz-states/lunar-stabilize/hyp: passed, 21 steps in 12 examples, max violation 0, p_upper_95 0.133</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/highway-braking/lin">
      <system-out>fuzz-rollouts/highway-braking/lin: passed, 316 steps in 88 examples, max violation 0, p_upper_95 0.00944</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/highway-braking/lin">
      <system-out>fuzz-states/highway-braking/lin: passed, 15 steps in 6 examples, max violation 0, p_upper_95 0.181</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/btd3_lin_seed0">
      <system-out>audit/highway-braking/btd3_lin_seed0: passed, 300 steps in 1 examples, max violation 0, p_upper_95 0.00994</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/btd3_lin_seed1">
      <system-out>audit/highway-braking/btd3_lin_seed1: passed, 300 steps in 1 examples, max violation 0, p_upper_95 0.00994</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/btd3_lin_seed2">
      <system-out>audit/highway-braking/btd3_lin_seed2: passed, 300 steps in 1 examples, max violation 0, p_upper_95 0.00994</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/btd3_pwl_seed0">
      <system-out>audit/highway-braking/btd3_pwl_seed0: passed, 300 steps in 1 examples, max violation 0, p_upper_95 0.00994</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/btd3_pwl_seed1">
      <system-out>audit/highway-braking/btd3_pwl_seed1: passed, 300 steps in 1 examples, max violation 0, p_upper_95 0.00994</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/btd3_pwl_seed2">
      <system-out>audit/highway-braking/btd3_pwl_seed2: passed, 300 steps in 1 examples, max violation 0, p_upper_95 0.00994</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/td3_none_seed0">
      <system-out>audit/highway-braking/td3_none_seed0: FAILED, 90 steps in 1 examples, max violation 17.9 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/td3_none_seed1">
      <system-out>audit/highway-braking/td3_none_seed1: FAILED, 16 steps in 1 examples, max violation 6.84 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/td3_none_seed2">
      <system-out>audit/highway-braking/td3_none_seed2: FAILED, 300 steps in 1 examples, max violation 9.64 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/lunar-stabilize/bsac_hyp_seed0">
      <system-out>audit/lunar-stabilize/bsac_hyp_seed0: passed, 214 steps in 1 examples, max violation 0, p_upper_95 0.0139</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/lunar-stabilize/bsac_lin_seed0">
      <system-out>audit/lunar-stabilize/bsac_lin_seed0: passed, 214 steps in 1 examples, max violation 0, p_upper_95 0.0139</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/lunar-stabilize/sac_none_seed0">
      <system-out>audit/lunar-stabilize/sac_none_seed0: FAILED, 528 steps in 1 examples, max violation 0.562 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/bsac_hyp_seed0">
      <system-out>audit/pendulum-avoid/bsac_hyp_seed0: passed, 200 steps in 1 examples, max violation 0, p_upper_95 0.0149</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/bsac_lin_seed0">
      <system-out>audit/pendulum-avoid/bsac_lin_seed0: passed, 200 steps in 1 examples, max violation 0, p_upper_95 0.0149</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/bsac_pwl_seed0">
      <system-out>audit/pendulum-avoid/bsac_pwl_seed0: passed, 200 steps in 1 examples, max violation 0, p_upper_95 0.0149</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/sac_none_seed0">
      <system-out>audit/pendulum-avoid/sac_none_seed0: FAILED, 200 steps in 1 examples, max violation 3.47 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/bsac_hyp_seed0">
      <system-out>audit/pendulum-stabilize/bsac_hyp_seed0: passed, 200 steps in 1 examples, max violation 0, p_upper_95 0.0149</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/bsac_lin_seed0">
      <system-out>audit/pendulum-stabilize/bsac_lin_seed0: passed, 200 steps in 1 examples, max violation 0, p_upper_95 0.0149</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/bsac_pwl_seed0">
      <system-out>audit/pendulum-stabilize/bsac_pwl_seed0: passed, 200 steps in 1 examples, max violation 0, p_upper_95 0.0149</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/sac_none_seed0">
      <system-out>audit/pendulum-stabilize/sac_none_seed0: FAILED, 200 steps in 1 examples, max violation 2.78 (informational: not required)</system-out>
    </testcase>
  </testsuite>
</testsuites>
