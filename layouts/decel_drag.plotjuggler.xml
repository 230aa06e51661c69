<?xml version='1.0' encoding='UTF-8'?>
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab containers="1" tab_name="forecast">
   <Container>
    <DockSplitter count="4" orientation="-" sizes="0.25;0.25;0.25;0.25">
     <DockArea name="forecast loads, N">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Dots">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/decel_drag/forecast_samples/riser_load/position"/>
       <curve color="#d62728" name="/decel_drag/forecast_samples/drag/position"/>
       <curve color="#aec7e8" name="/decel_drag/forecast_samples/riser_load_p05/position"/>
       <curve color="#aec7e8" name="/decel_drag/forecast_samples/riser_load_p95/position"/>
      </plot>
     </DockArea>
     <DockArea name="forecast speed, m/s">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Dots">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1ac938" name="/decel_drag/forecast_samples/speed/position"/>
       <curve color="#98df8a" name="/decel_drag/forecast_samples/speed_p05/position"/>
       <curve color="#98df8a" name="/decel_drag/forecast_samples/speed_p95/position"/>
      </plot>
     </DockArea>
     <DockArea name="forecast theta from the vertical, rad">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Dots">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#ff7f0e" name="/decel_drag/forecast_samples/theta/position"/>
      </plot>
     </DockArea>
     <DockArea name="forecast altitude from the forecast start, m">
      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Dots">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#9467bd" name="/decel_drag/forecast_samples/altitude/position"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="0"/>
 <Plugins>
  <plugin ID="ROS2 Topic Subscriber">
   <use_header_stamp value="true"/>
   <discard_large_arrays value="true"/>
   <max_array_size value="100"/>
   <boolean_strings_to_number value="true"/>
   <remove_suffix_from_strings value="true"/>
   <selected_topics>
    <topic name="/decel_drag/forecast_samples"/>
   </selected_topics>
  </plugin>
 </Plugins>
 <previouslyLoaded_Streamer name="ROS2 Topic Subscriber"/>
</root>
