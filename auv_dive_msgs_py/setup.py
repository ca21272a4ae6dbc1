from setuptools import setup

package_name = 'auv_dive_msgs_py'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name] + [package_name + '.' + room for room in ('bag', 'interface', 'runtime', 'scenario', 'serial', 'vehicle')],
    package_data={package_name: ['py.typed', 'runtime/dds_profile.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='AUV dive SIL maintainers',
    maintainer_email='auv-dive@example.org',
    description='The shared contract of the AUV diving SIL: vehicle design model, topic names, QoS, frames, message conversion and the rosbag2 MCAP format.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            
        ],
    },
)
