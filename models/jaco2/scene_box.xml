<mujoco model="jaco2 scene with a box">
  <!-- scene.xml plus task T3's obstacle: a static box (contype 1 / conaffinity 3 like the environment) whose
       pose sctqp.study.tasks.place_box sets per trial (model.body_pos). -->
  <include file="scene.xml"/>
  <worldbody>
    <body name="box" pos="0.45 0 -0.2">
      <geom name="box" class="environment" type="box" size="0.035 0.035 0.25" rgba="0.7 0.3 0.2 1"/>
    </body>
  </worldbody>
</mujoco>
